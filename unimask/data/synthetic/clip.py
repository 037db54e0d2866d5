"""`Clip`: a motion on a skeleton, in the skeleton's y-up frame (see :mod:`unimask.data.synthetic`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from unimask.skeleton import Skeleton, fk


@dataclass(frozen=True, eq=False)
class Clip:
    """A motion on a skeleton, in the skeleton's y-up frame (see the module docstring).

    Attributes:
        name: the generator's name ("idle", "walk", ...).
        skeleton: the kinematic tree (Human3.6M, 32 joints).
        fps: frame rate [Hz].
        local_rot: (T, J, 3, 3) local joint rotations (column vectors, as :func:`unimask.skeleton.fk`).
        root_pos: (T, 3) root (hips) position [m]; y is the height above the ground.
        events: named instants [s] from the clip start, e.g. "reach_start" for a handover.
        meta: the generator's parameters and derived facts (seed, hand, target [m], ...).
    """

    name: str
    skeleton: Skeleton
    fps: float
    local_rot: np.ndarray
    root_pos: np.ndarray
    events: dict[str, float] = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"clip {self.name!r}: fps must be a positive number [Hz], got {self.fps}")
        rot = np.array(self.local_rot, dtype=np.float64)
        root = np.array(self.root_pos, dtype=np.float64)
        frames, joints = rot.shape[0] if rot.ndim else 0, self.skeleton.num_joints
        if rot.shape != (frames, joints, 3, 3) or root.shape != (frames, 3):
            raise ValueError(
                f"clip {self.name!r}: local_rot {rot.shape} and root_pos {root.shape}; "
                f"expected (T, {joints}, 3, 3) and (T, 3) with the same T"
            )
        if not (np.isfinite(rot).all() and np.isfinite(root).all()):
            raise ValueError(f"clip {self.name!r}: local_rot and root_pos must be finite")
        for array in (rot, root):
            array.setflags(write=False)
        object.__setattr__(self, "local_rot", rot)
        object.__setattr__(self, "root_pos", root)

    @property
    def num_frames(self) -> int:
        return self.root_pos.shape[0]

    @property
    def duration(self) -> float:
        """Length of the clip [s] (number of frames / fps)."""
        return self.num_frames / self.fps

    def times(self) -> np.ndarray:
        """(T,) frame times [s] from the clip start."""
        return np.arange(self.num_frames) / self.fps

    def positions(self) -> np.ndarray:
        """(T, J, 3) global joint positions [m] by forward kinematics."""
        return fk(self.skeleton, self.local_rot, self.root_pos)
