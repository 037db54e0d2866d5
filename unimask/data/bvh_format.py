"""The BVH format shared by the reader and the writer: the motion, its checks, the channel layout and
the conversions between frame values and rotations. The public API is :mod:`unimask.data.bvh`."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from unimask.rotations import euler_to_matrix, matrix_to_euler
from unimask.skeleton import Skeleton, fk

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
CHANNEL_NAMES = POSITION_CHANNELS + ROTATION_CHANNELS
_CANONICAL_CHANNEL = {name.lower(): name for name in CHANNEL_NAMES}

# Metres per file unit that :func:`guess_scale` chooses among.
SCALE_CANDIDATES = {
    "m": 1.0,
    "cm": 0.01,
    "mm": 0.001,
    "inch": 0.0254,
    "cmu": 0.0254 / 0.45,  # CMU's ASF/BVH unit: inches / 0.45 ≈ 0.056444 m
}
TYPICAL_HEIGHT_M = 1.7
_WRITE_TOLERANCE = 1e-6  # [rad] or [m]: how far a value without a channel may be from its implied value
# Joints nested deeper than this are refused (a body is ~10 deep; the parser and FK recurse per level).
MAX_DEPTH = 200


class BVHError(ValueError):
    """A BVH file that cannot be read; the message starts with ``path:line:`` (or ``path:`` for the whole file).

    Attributes:
        path: the file, as given.
        line: 1-based line number, or None when the error concerns the whole file (e.g. it is missing).
        reason: the message without the location.
    """

    def __init__(self, path: str | os.PathLike, line: int | None, reason: str) -> None:
        where = f"{path}" if line is None else f"{path}:{line}"
        super().__init__(f"{where}: {reason}")
        self.path = str(path)
        self.line = line
        self.reason = reason

    def __reduce__(self):  # keep the three-argument constructor picklable
        return type(self), (self.path, self.line, self.reason)


@dataclass(frozen=True, eq=False)
class BVHMotion:
    """A BVH file's skeleton and motion, lengths in metres.

    Attributes:
        skeleton: joints in file order (End Sites included); offsets [m] from the OFFSET lines.
        channels: per joint, its channel names in file order (empty for End Sites).
        frame_time: time between frames [s].
        local_rot: (T, J, 3, 3) local rotation matrices.
        root_pos: (T, 3) root translation [m] such that ``fk(skeleton, local_rot, root_pos)`` puts the root at
            its position channels; zero on axes without a channel.
        frame_offsets: (T, J, 3) per-frame offsets from the parent [m] when a non-root joint has position
            channels (their values replace OFFSET on the axes they cover; the root's row is its OFFSET);
            None otherwise.
        scale: metres per file unit used when reading, and used again by :func:`write_bvh`.
    """

    skeleton: Skeleton
    channels: tuple[tuple[str, ...], ...]
    frame_time: float
    local_rot: np.ndarray
    root_pos: np.ndarray
    frame_offsets: np.ndarray | None = None
    scale: float = 1.0

    def __post_init__(self) -> None:
        num_joints = self.skeleton.num_joints
        local_rot = _frozen_array(self.local_rot)
        if local_rot.ndim != 4:
            raise ValueError(f"BVHMotion.local_rot has shape {local_rot.shape}; expected (T, {num_joints}, 3, 3)")
        num_frames = local_rot.shape[0]
        _check_shape("local_rot", local_rot, (num_frames, num_joints, 3, 3))
        object.__setattr__(self, "local_rot", local_rot)
        object.__setattr__(self, "root_pos", _frozen_array(self.root_pos))
        _check_shape("root_pos", self.root_pos, (num_frames, 3))
        if self.frame_offsets is not None:
            object.__setattr__(self, "frame_offsets", _frozen_array(self.frame_offsets))
            _check_shape("frame_offsets", self.frame_offsets, (num_frames, num_joints, 3))
        _check_channels(self.channels, self.skeleton)
        _check_positive("frame_time", self.frame_time, "[s]")
        _check_positive("scale", self.scale, "[m per file unit]")
        object.__setattr__(self, "channels", tuple(tuple(c) for c in self.channels))
        object.__setattr__(self, "frame_time", float(self.frame_time))
        object.__setattr__(self, "scale", float(self.scale))

    @property
    def fps(self) -> float:
        """Frame rate [Hz]."""
        return 1.0 / self.frame_time

    @property
    def num_frames(self) -> int:
        return self.local_rot.shape[0]

    def positions(self) -> np.ndarray:
        """(T, J, 3) global joint positions [m] by forward kinematics."""
        if self.frame_offsets is None:
            return fk(self.skeleton, self.local_rot, self.root_pos)
        return _fk_frame_offsets(self.skeleton.parents, self.frame_offsets, self.local_rot, self.root_pos)


def guess_scale(skeleton: Skeleton) -> float:
    """Metres per file unit for a skeleton whose offsets are in file units.

    Picks, among :data:`SCALE_CANDIDATES` (m, cm, mm, inch, CMU's inch/0.45), the scale that brings the rest
    pose's size closest to :data:`TYPICAL_HEIGHT_M` (1.7 m) in ratio. The size is the largest side of the rest
    pose's bounding box: the height of a standing figure, or its arm span in a T-pose, which is about the same.
    A skeleton of zero size gets 1.0.
    """
    rest = fk(skeleton, np.broadcast_to(np.eye(3), (skeleton.num_joints, 3, 3)))  # (J, 3)
    size = float(np.max(rest.max(axis=0) - rest.min(axis=0)))
    if not size > 0.0:
        return 1.0
    return min(SCALE_CANDIDATES.values(), key=lambda s: abs(math.log(size * s / TYPICAL_HEIGHT_M)))


# --- validation helpers --------------------------------------------------------------------------------


def _frozen_array(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def _check_shape(name: str, a: np.ndarray, expected: tuple[int, ...]) -> None:
    if a.shape != expected:
        raise ValueError(f"BVHMotion.{name} has shape {a.shape}; expected {expected}")


def _check_positive(name: str, value: float, unit: str) -> None:
    if not (isinstance(value, (int, float, np.floating)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number {unit}, got {value!r}")


def _check_channels(channels: Sequence[Sequence[str]], skeleton: Skeleton) -> None:
    if len(channels) != skeleton.num_joints:
        raise ValueError(f"BVHMotion.channels has {len(channels)} entries; expected one per joint "
                         f"({skeleton.num_joints})")
    for name, joint_channels in zip(skeleton.joint_names, channels):
        unknown = [c for c in joint_channels if c not in CHANNEL_NAMES]
        if unknown or len(set(joint_channels)) != len(joint_channels):
            raise ValueError(f"joint {name!r} has channels {tuple(joint_channels)}; expected distinct names "
                             f"from {', '.join(CHANNEL_NAMES)}")


# --- channel layout and conversions ----------------------------------------------------------------------


@dataclass(frozen=True)
class _Layout:
    """Where each joint's channels sit in a frame row.

    ``rot_order[j]`` lists joint j's rotation axes in channel order, then the axes it lacks;
    ``rot_col[j, k]`` is the column of the k-th of those angles and ``pos_col[j, a]`` that of the position
    along axis a (x, y, z); -1 marks a missing channel.
    """

    rot_order: tuple[str, ...]
    rot_col: np.ndarray  # (J, 3) int
    pos_col: np.ndarray  # (J, 3) int
    labels: tuple[str, ...]  # (C,) "<joint> <channel>", for messages

    @classmethod
    def build(cls, channels: Sequence[Sequence[str]], names: Sequence[str], joint_order: Sequence[int]) -> _Layout:
        """Columns numbered by visiting joints in ``joint_order`` and their channels in order."""
        num_joints = len(channels)
        rot_col = np.full((num_joints, 3), -1)
        pos_col = np.full((num_joints, 3), -1)
        rot_order = ["xyz"] * num_joints
        labels: list[str] = []
        for j in joint_order:
            axes = ""
            for channel in channels[j]:
                axis = channel[0].lower()
                if channel in POSITION_CHANNELS:
                    pos_col[j, "xyz".index(axis)] = len(labels)
                else:
                    rot_col[j, len(axes)] = len(labels)
                    axes += axis
                labels.append(f"{names[j]} {channel}")
            rot_order[j] = axes + "".join(a for a in "xyz" if a not in axes)
        return cls(tuple(rot_order), rot_col, pos_col, tuple(labels))

    def order_groups(self) -> dict[str, np.ndarray]:
        """Joint indices per rotation order, so that each order is converted in one batched call."""
        return {order: np.flatnonzero(np.asarray(self.rot_order) == order) for order in sorted(set(self.rot_order))}


def _values_to_motion(values: np.ndarray, layout: _Layout, skeleton_file: Skeleton,
                      channels: tuple[tuple[str, ...], ...], frame_time: float, scale: float) -> BVHMotion:
    """Frame values (T, C) [file units, deg] to a motion [m, rotation matrices]."""
    num_frames = values.shape[0]
    padded = np.concatenate([values, np.zeros((num_frames, 1))], axis=1)  # column -1 reads zero
    angles = np.deg2rad(padded[:, layout.rot_col])  # (T, J, 3)
    local_rot = np.empty(angles.shape + (3,))  # (T, J, 3, 3)
    for order, joints in layout.order_groups().items():
        local_rot[:, joints] = euler_to_matrix(angles[:, joints], order)
    offsets_m = skeleton_file.offsets * scale  # (J, 3)
    frame_offsets = np.where(layout.pos_col >= 0, padded[:, layout.pos_col] * scale, offsets_m)  # (T, J, 3)
    root_pos = frame_offsets[:, 0] - offsets_m[0]
    frame_offsets[:, 0] = offsets_m[0]
    has_joint_translation = bool(np.any(layout.pos_col[1:] >= 0))
    skeleton = Skeleton(skeleton_file.name, skeleton_file.joint_names, skeleton_file.parents, offsets_m)
    return BVHMotion(skeleton, channels, frame_time, local_rot, root_pos,
                     frame_offsets if has_joint_translation else None, scale)


def _motion_to_values(path: str | os.PathLike, motion: BVHMotion, layout: _Layout) -> np.ndarray:
    """A motion to frame values (T, C) [file units, deg]; fails if a value needs a missing channel."""
    angles = np.empty(motion.local_rot.shape[:-1])  # (T, J, 3) [rad]
    for order, joints in layout.order_groups().items():
        angles[:, joints] = matrix_to_euler(motion.local_rot[:, joints], order)
    offsets = motion.skeleton.offsets
    trans = np.array(np.broadcast_to(offsets, angles.shape) if motion.frame_offsets is None
                     else motion.frame_offsets)  # (T, J, 3) [m]
    trans[:, 0] = offsets[0] + motion.root_pos
    _check_unrepresented(path, motion, angles, layout.rot_col, "rotation [rad]")
    _check_unrepresented(path, motion, trans - offsets, layout.pos_col, "translation from OFFSET [m]")
    values = np.zeros((motion.num_frames, len(layout.labels)))
    joints, k = np.nonzero(layout.rot_col >= 0)
    values[:, layout.rot_col[joints, k]] = np.rad2deg(angles[:, joints, k])
    joints, k = np.nonzero(layout.pos_col >= 0)
    values[:, layout.pos_col[joints, k]] = trans[:, joints, k] / motion.scale
    return values


def _check_unrepresented(path: str | os.PathLike, motion: BVHMotion, amounts: np.ndarray, columns: np.ndarray,
                         what: str) -> None:
    """Raise if ``amounts`` (T, J, 3) is non-zero where ``columns`` (J, 3) has no channel."""
    excess = np.abs(np.where(columns < 0, amounts, 0.0)).max(axis=(0, 2), initial=0.0)  # (J,)
    for j in np.flatnonzero(excess > _WRITE_TOLERANCE):
        raise ValueError(f"{path}: joint {motion.skeleton.joint_names[j]!r} has a {what} of up to {excess[j]:.3g} "
                         f"on an axis without a channel (channels: {' '.join(motion.channels[j]) or 'none'}); "
                         "expected zero there")


def _fk_frame_offsets(parents: Sequence[int], offsets: np.ndarray, local_rot: np.ndarray,
                      root_pos: np.ndarray) -> np.ndarray:
    """The rule of :func:`unimask.skeleton.fk` with per-frame offsets (T, J, 3) [m]; returns (T, J, 3) [m]."""
    global_rot = np.empty_like(local_rot)  # (T, J, 3, 3)
    pos = np.empty(offsets.shape)
    for j, p in enumerate(parents):
        if p < 0:
            global_rot[:, j] = local_rot[:, j]
            pos[:, j] = offsets[:, j] + root_pos
        else:
            global_rot[:, j] = global_rot[:, p] @ local_rot[:, j]
            pos[:, j] = pos[:, p] + (global_rot[:, p] @ offsets[:, j, :, None])[..., 0]
    return pos
