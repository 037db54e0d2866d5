"""Retargeting with mink IK, one concept per module, re-exported here under the names users import:

- :mod:`sim.ik`: the IK plumbing both use (name lookups, the kinematic copy, the differential-IK iteration);
- :mod:`sim.arm`: a hand target → arm joint targets (:class:`ArmRetargeter`);
- :mod:`sim.avatar`: human keypoints → avatar joint targets (:class:`AvatarRetargeter`, the scaling).
"""

from sim.arm import ArmCommand, ArmRetargeter
from sim.avatar import (
                        H36M_AVATAR_MAP,
                        AvatarCommand,
                        AvatarMap,
                        AvatarRetargeter,
                        avatar_segment_lengths,
                        keypoint_error,
                        scale_keypoints,
)
from sim.ik import IK_DT, IK_SOLVER

__all__ = [
    "H36M_AVATAR_MAP",
    "IK_DT",
    "IK_SOLVER",
    "ArmCommand",
    "ArmRetargeter",
    "AvatarCommand",
    "AvatarMap",
    "AvatarRetargeter",
    "avatar_segment_lengths",
    "keypoint_error",
    "scale_keypoints",
]
