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

from __future__ import annotations

import contextlib
import math
import os
import re
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import numpy as np

from unimask.fileio import TextFileError, read_text
from unimask.rotations import euler_to_matrix, matrix_to_euler
from unimask.skeleton import Skeleton, fk

__all__ = [
    "BVHError",
    "BVHMotion",
    "CHANNEL_NAMES",
    "SCALE_CANDIDATES",
    "guess_scale",
    "read_bvh",
    "write_bvh",
]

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
_NUMBER_FORMAT = "%.9f"
_TOKEN = re.compile(r"[{}]|[^\s{}]+")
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


def read_bvh(path: str | os.PathLike, scale: float | None = None) -> BVHMotion:
    """Read a BVH file.

    Args:
        path: the file.
        scale: metres per file unit; None guesses it from the skeleton's size (see :func:`guess_scale`).
            The scale used is ``motion.scale``.

    Returns:
        The motion, lengths in metres.

    Raises:
        BVHError: the file is missing, empty or malformed; the message names the file, the line and what
            was expected.
        ValueError: ``scale`` is not a positive number.
    """
    if scale is not None:
        _check_positive("scale", scale, "[m per file unit]")
    lines = _read_lines(path)
    motion_line = _find_motion_line(path, lines)
    hierarchy = _parse_hierarchy(_Tokens(path, lines[: motion_line - 1]))
    header = _parse_motion_header(path, lines, motion_line)
    layout = _Layout.build(hierarchy.channels, hierarchy.names, range(len(hierarchy.names)))
    values = _parse_frames(path, header, layout)
    skeleton_file = Skeleton(Path(path).stem, tuple(hierarchy.names), tuple(hierarchy.parents),
                             np.asarray(hierarchy.offsets, dtype=np.float64).reshape(-1, 3))
    scale = guess_scale(skeleton_file) if scale is None else float(scale)
    return _values_to_motion(values, layout, skeleton_file, tuple(hierarchy.channels), header.frame_time, scale)


def write_bvh(path: str | os.PathLike, motion: BVHMotion) -> None:
    """Write a motion as BVH, atomically (a temporary file in the same folder, then ``os.replace``).

    The hierarchy and channel layout are ``motion``'s; a leaf joint without channels is written as an End Site.
    Lengths are written in file units (divided by ``motion.scale``) and angles in degrees, with 9 decimals.

    Raises:
        ValueError: a rotation or position needs a channel the joint lacks (e.g. a non-identity rotation on
            a joint without rotation channels).
    """
    roots = [j for j, p in enumerate(motion.skeleton.parents) if p < 0]
    if roots != [0]:
        raise ValueError(f"{path}: BVH holds one tree; the skeleton has roots {roots}, expected joint 0 only")
    order = _depth_first(motion.skeleton.parents)
    layout = _Layout.build(motion.channels, motion.skeleton.joint_names, order)
    values = _motion_to_values(path, motion, layout)  # (T, C)

    def write(fh: TextIO) -> None:
        fh.write("HIERARCHY\n")
        fh.writelines(f"{line}\n" for line in _hierarchy_lines(motion, 0, 0))
        fh.write(f"MOTION\nFrames: {motion.num_frames}\nFrame Time: {motion.frame_time!r}\n")
        if values.size:
            np.savetxt(fh, values, fmt=_NUMBER_FORMAT, delimiter=" ")

    _write_atomic(Path(path), write)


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


# --- reading: text to hierarchy --------------------------------------------------------------------------


@dataclass
class _Hierarchy:
    """The HIERARCHY section, in file units; joints in file order."""

    names: list[str]
    parents: list[int]
    offsets: list[tuple[float, float, float]]
    channels: list[tuple[str, ...]]


class _Tokens:
    """The hierarchy's words and braces, each with its 1-based line number."""

    def __init__(self, path: str | os.PathLike, lines: Sequence[str]) -> None:
        self.path = path
        self.items = [(n, t) for n, line in enumerate(lines, 1) for t in _TOKEN.findall(line)]
        self.pos = 0
        self.last_line = max(len(lines), 1)

    def error(self, line: int, reason: str) -> BVHError:
        return BVHError(self.path, line, reason)

    def peek(self) -> tuple[int, str] | None:
        return self.items[self.pos] if self.pos < len(self.items) else None

    def take(self, expected: str) -> tuple[int, str]:
        """The next token; ``expected`` describes it for the error at the end of the hierarchy."""
        item = self.peek()
        if item is None:
            raise self.error(self.last_line, f"hierarchy ends early; expected {expected}")
        self.pos += 1
        return item

    def expect(self, word: str) -> int:
        """Consume ``word`` (case-insensitive) and return its line."""
        line, token = self.take(repr(word))
        if token.lower() != word.lower():
            raise self.error(line, f"found {token!r}; expected {word!r}")
        return line

    def rest_of_line(self, line: int) -> list[str]:
        """Consume the tokens left on ``line`` up to (not including) an opening brace."""
        words = []
        while (item := self.peek()) is not None and item[0] == line and item[1] != "{":
            words.append(item[1])
            self.pos += 1
        return words

    def number(self, what: str) -> float:
        line, token = self.take(what)
        try:
            value = float(token)
        except ValueError:
            raise self.error(line, f"found {token!r}; expected {what}") from None
        if not math.isfinite(value):
            raise self.error(line, f"found {token!r}; expected a finite {what}")
        return value


def _read_lines(path: str | os.PathLike) -> list[str]:
    try:
        text = read_text(path, "BVH file")
    except FileNotFoundError:
        raise BVHError(path, None, "cannot read the file (no such file); expected a readable BVH file") from None
    except TextFileError as err:
        raise BVHError(path, err.line, err.reason) from None
    if not text.strip():
        raise BVHError(path, 1, "the file is empty; expected 'HIERARCHY'")
    return text.splitlines()


def _find_motion_line(path: str | os.PathLike, lines: Sequence[str]) -> int:
    """1-based number of the 'MOTION' line."""
    for n, line in enumerate(lines, 1):
        if line.strip().upper() == "MOTION":
            return n
    raise BVHError(path, len(lines), "no MOTION section; expected a line 'MOTION' after the hierarchy")


def _parse_hierarchy(tokens: _Tokens) -> _Hierarchy:
    tokens.expect("HIERARCHY")
    tokens.expect("ROOT")
    hierarchy = _Hierarchy([], [], [], [])
    _parse_joint(tokens, hierarchy, parent=-1, keyword="ROOT", depth=0)
    if (item := tokens.peek()) is not None:
        raise tokens.error(item[0], f"found {item[1]!r} after the root joint; expected 'MOTION' "
                                    "(one ROOT per file)")
    return hierarchy


def _parse_joint(tokens: _Tokens, hierarchy: _Hierarchy, parent: int, keyword: str, depth: int) -> None:
    """A ROOT or JOINT block, its keyword already consumed; ``depth``: joints above it."""
    keyword_line = tokens.items[tokens.pos - 1][0]
    if depth > MAX_DEPTH:
        raise tokens.error(keyword_line, f"joints nested {depth} deep; expected at most {MAX_DEPTH}")
    name = " ".join(tokens.rest_of_line(keyword_line))
    if not name:
        raise tokens.error(keyword_line, f"{keyword} without a name; expected '{keyword} <name>'")
    index = len(hierarchy.names)
    hierarchy.names.append(name)
    hierarchy.parents.append(parent)
    tokens.expect("{")
    hierarchy.offsets.append(_parse_offset(tokens))
    hierarchy.channels.append(_parse_channels(tokens))
    while True:
        line, token = tokens.take("'JOINT', 'End Site' or '}'")
        if token == "}":
            return
        if token.upper() == "JOINT":
            _parse_joint(tokens, hierarchy, index, "JOINT", depth + 1)
        elif token.lower() == "end":
            tokens.expect("Site")
            _parse_end_site(tokens, hierarchy, index)
        else:
            raise tokens.error(line, f"found {token!r} in joint {name!r}; expected 'JOINT', 'End Site' or '}}'")


def _parse_offset(tokens: _Tokens) -> tuple[float, float, float]:
    tokens.expect("OFFSET")
    return (tokens.number("an X offset"), tokens.number("a Y offset"), tokens.number("a Z offset"))


def _parse_channels(tokens: _Tokens) -> tuple[str, ...]:
    """An optional 'CHANNELS n name...' line; a joint without one has no channels."""
    item = tokens.peek()
    if item is None or item[1].upper() != "CHANNELS":
        return ()
    tokens.pos += 1
    line, count = tokens.take("a channel count")
    if not count.isdigit() or int(count) > len(CHANNEL_NAMES):
        raise tokens.error(line, f"channel count {count!r}; expected a whole number from 0 to {len(CHANNEL_NAMES)}")
    names = tuple(_channel_name(tokens) for _ in range(int(count)))
    if len(set(names)) != len(names):
        raise tokens.error(line, f"repeated channel in {' '.join(names)}; expected each channel at most once")
    return names


def _channel_name(tokens: _Tokens) -> str:
    line, token = tokens.take("a channel name")
    name = _CANONICAL_CHANNEL.get(token.lower())
    if name is None:
        raise tokens.error(line, f"unknown channel {token!r}; expected one of {', '.join(CHANNEL_NAMES)}")
    return name


def _parse_end_site(tokens: _Tokens, hierarchy: _Hierarchy, parent: int) -> None:
    name = f"{hierarchy.names[parent]}_Site"
    suffix = 2
    while name in hierarchy.names:
        name, suffix = f"{hierarchy.names[parent]}_Site{suffix}", suffix + 1
    hierarchy.names.append(name)
    hierarchy.parents.append(parent)
    tokens.expect("{")
    hierarchy.offsets.append(_parse_offset(tokens))
    hierarchy.channels.append(())
    tokens.expect("}")


# --- reading: text to frame values -----------------------------------------------------------------------


@dataclass(frozen=True)
class _MotionHeader:
    frames_line: int  # 1-based line of 'Frames:'
    num_frames: int
    frame_time: float  # [s]
    rows: list[tuple[int, str]]  # (1-based line, text) of every non-blank line after 'Frame Time:'


def _next_content_line(lines: Sequence[str], after: int) -> int:
    """1-based number of the first non-blank line after line ``after`` (len(lines) + 1 if none)."""
    n = after + 1
    while n <= len(lines) and not lines[n - 1].strip():
        n += 1
    return n


def _header_field(path: str | os.PathLike, lines: Sequence[str], n: int, pattern: str, expected: str) -> str:
    text = lines[n - 1].strip() if n <= len(lines) else ""
    match = re.fullmatch(pattern, text, flags=re.IGNORECASE)
    if match is None:
        found = f"found {text!r}" if text else "found nothing"
        raise BVHError(path, min(n, len(lines)), f"{found}; expected {expected}")
    return match[1]


def _parse_motion_header(path: str | os.PathLike, lines: Sequence[str], motion_line: int) -> _MotionHeader:
    frames_line = _next_content_line(lines, motion_line)
    count = _header_field(path, lines, frames_line, r"Frames\s*:\s*(\S+)", "'Frames: <count>'")
    if not count.isdigit():
        raise BVHError(path, frames_line, f"frame count {count!r}; expected a whole number")
    time_line = _next_content_line(lines, frames_line)
    time_text = _header_field(path, lines, time_line, r"Frame\s+Time\s*:\s*(\S+)", "'Frame Time: <seconds>'")
    try:
        frame_time = float(time_text)
    except ValueError:
        frame_time = math.nan
    if not (math.isfinite(frame_time) and frame_time > 0):
        raise BVHError(path, time_line, f"Frame Time {time_text!r}; expected a positive number of seconds")
    rows = [(n, lines[n - 1]) for n in range(time_line + 1, len(lines) + 1) if lines[n - 1].strip()]
    return _MotionHeader(frames_line, int(count), frame_time, rows)


def _parse_frames(path: str | os.PathLike, header: _MotionHeader, layout: _Layout) -> np.ndarray:
    """(T, C) channel values in file units and degrees; every value checked to be a finite number."""
    num_columns = len(layout.labels)
    values = np.empty((len(header.rows), num_columns))
    for i, (n, text) in enumerate(header.rows):
        fields = text.split()
        if len(fields) != num_columns:
            raise BVHError(path, n, f"frame row has {len(fields)} values; expected {num_columns} (one per channel)")
        try:
            values[i] = np.asarray(fields, dtype=np.float64)
        except ValueError:
            column = next(c for c, f in enumerate(fields) if not _is_float(f))
            raise _bad_value(path, n, column, fields[column], layout) from None
    rows, columns = np.nonzero(~np.isfinite(values))
    if rows.size:
        row, column = int(rows[0]), int(columns[0])
        raise _bad_value(path, header.rows[row][0], column, header.rows[row][1].split()[column], layout)
    if len(header.rows) != header.num_frames:
        raise BVHError(path, header.frames_line, f"Frames: {header.num_frames} but {len(header.rows)} frame rows "
                                                 f"follow; expected {header.num_frames} rows of {num_columns} values")
    return values


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _bad_value(path: str | os.PathLike, line: int, column: int, text: str, layout: _Layout) -> BVHError:
    return BVHError(path, line, f"column {column + 1} ({layout.labels[column]}) is {text!r}; expected a finite "
                                "number")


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


# --- writing ---------------------------------------------------------------------------------------------


def _depth_first(parents: Sequence[int]) -> list[int]:
    """Joints in the order the hierarchy is written: each joint, then its children's subtrees in index order."""
    children: dict[int, list[int]] = {}
    for j, p in enumerate(parents):
        children.setdefault(p, []).append(j)
    order: list[int] = []
    stack = list(reversed(children.get(-1, [])))
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(children.get(j, [])))
    return order


def _hierarchy_lines(motion: BVHMotion, j: int, depth: int) -> list[str]:
    """The ROOT/JOINT/End Site block of joint ``j`` and its subtree, in file units."""
    pad = "\t" * depth
    children = motion.skeleton.children(j)
    offset = " ".join(_NUMBER_FORMAT % v for v in motion.skeleton.offsets[j] / motion.scale)
    name = motion.skeleton.joint_names[j]
    if not children and not motion.channels[j] and depth > 0:
        return [f"{pad}End Site", f"{pad}{{", f"{pad}\tOFFSET {offset}", f"{pad}}}"]
    channels = motion.channels[j]
    lines = [f"{pad}{'ROOT' if depth == 0 else 'JOINT'} {name}", f"{pad}{{", f"{pad}\tOFFSET {offset}",
             f"{pad}\tCHANNELS {len(channels)} {' '.join(channels)}".rstrip()]
    for child in children:
        lines += _hierarchy_lines(motion, child, depth + 1)
    return lines + [f"{pad}}}"]


def _write_atomic(path: Path, write: Callable[[TextIO], None]) -> None:
    """Call ``write(file)`` on a temporary file next to ``path``, then move it onto ``path``."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
            write(fh)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
