"""Read and write Biovision Hierarchy (BVH) motion capture files.

Conventions (stated once, used everywhere in this module):

- Any channel layout: every joint may carry any distinct subset of the six channels
  ``Xposition Yposition Zposition Xrotation Yrotation Zrotation``, in any order (3 and 6 are the usual counts).
- Rotation channels are intrinsic Euler angles [deg] applied in the order they are listed:
  ``Zrotation Yrotation Xrotation`` gives ``L = Rz @ Ry @ Rx`` (column vectors, as in :mod:`unimask.rotations`).
  An axis without a channel has angle zero.
- Position channels give the joint's position in its parent's frame and replace its ``OFFSET`` on the axes
  they cover (the common reading, e.g. files whose every joint repeats its OFFSET in position channels).
- End Sites become joints named ``<parent>_Site`` (made unique with a number) with no channels.
- Lengths are multiplied by ``scale`` [m per file unit] on reading and divided by it on writing.

Shapes: T frames, J joints (End Sites included), C channels in all.
"""

from unimask.data.bvh_format import CHANNEL_NAMES, MAX_DEPTH, SCALE_CANDIDATES, BVHError, BVHMotion, guess_scale
from unimask.data.bvh_read import read_bvh
from unimask.data.bvh_write import write_bvh

__all__ = [
    "BVHError",
    "BVHMotion",
    "CHANNEL_NAMES",
    "MAX_DEPTH",
    "SCALE_CANDIDATES",
    "guess_scale",
    "read_bvh",
    "write_bvh",
]
