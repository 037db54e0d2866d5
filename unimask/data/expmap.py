"""Reading the exponential-map text releases (Human3.6M and CMU-Mocap) and turning them into positions.

Both releases store one frame per row: triple 0 is the root translation, triple 1 the root rotation and
triple ``j + 1`` joint ``j``'s local exp-map, written for the row-vector FK of the original code. Local
rotations in our column-vector convention are therefore the transposes: ``L_j = R(r_j)^T = R(-r_j)``.

In Human3.6M the root triples are per-frame deltas (translation in mm in the previous root frame, rotation
as a delta exp-map); in CMU they are absolute. ``frame="benchmark"`` zeroes them, as the published tables
do; ``frame="world"`` turns them into a world trajectory for the testbed (integrating deltas).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from unimask.fileio import TextFileError, read_text
from unimask.rotations import expmap_to_matrix
from unimask.skeleton import Skeleton, fk

__all__ = ["DataError", "Sequence", "read_expmap_file", "expmap_to_positions", "FRAMES"]

FRAMES = ("benchmark", "world")
Frame = Literal["benchmark", "world"]


class DataError(ValueError):
    """A data file or folder is not what the loader expects; the message names the file (and line)."""


@dataclass(frozen=True, eq=False)
class Sequence:
    """One recording as joint positions.

    Attributes:
        subject: e.g. "S5" (Human3.6M) or "test" / "train" (CMU).
        action: e.g. "walking".
        subaction: 1-based take number.
        positions: (T, J, 3) joint positions [m] in the chosen frame.
        fps: frame rate of ``positions`` [Hz].
        frame: "benchmark" (root zeroed) or "world" (root trajectory integrated).
        path: the source file.
    """

    subject: str
    action: str
    subaction: int
    positions: np.ndarray
    fps: float
    frame: str
    path: Path

    @property
    def num_frames(self) -> int:
        return self.positions.shape[0]


def read_expmap_file(path: str | Path, values_per_row: int) -> np.ndarray:
    """Parse one release file into a (T, values_per_row) float64 array.

    A trailing comma on each row (the CMU release) is accepted. Errors name the file and line.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such file")
    try:
        lines = read_text(path, "exp-map text file").splitlines()
    except TextFileError as err:
        raise DataError(str(err)) from None
    rows = [line.strip().rstrip(",") for line in lines]
    rows = [r for r in rows if r]
    if not rows:
        raise DataError(f"{path}: file is empty; expected rows of {values_per_row} comma-separated numbers")
    for number, row in enumerate(rows, start=1):
        count = row.count(",") + 1
        if count != values_per_row:
            raise DataError(f"{path}:{_line_of(lines, number)}: {count} values; expected {values_per_row}")
    try:
        data = np.array(",".join(rows).split(","), dtype=np.float64).reshape(len(rows), values_per_row)
    except ValueError:
        bad_row, bad_col = _first_non_numeric(rows)
        raise DataError(
            f"{path}:{_line_of(lines, bad_row)}: value {bad_col + 1} is not a number; expected a float"
        ) from None
    finite = np.isfinite(data)
    if not finite.all():
        r, c = np.argwhere(~finite)[0]
        raise DataError(f"{path}:{_line_of(lines, r + 1)}: value {c + 1} is {data[r, c]}; expected a finite float")
    return data


def _line_of(lines: list[str], nonblank_row: int) -> int:
    """1-based file line of the n-th non-blank row."""
    seen = 0
    for i, line in enumerate(lines, start=1):
        if line.strip().rstrip(","):
            seen += 1
            if seen == nonblank_row:
                return i
    return len(lines)


def _first_non_numeric(rows: list[str]) -> tuple[int, int]:
    for r, row in enumerate(rows, start=1):
        for c, value in enumerate(row.split(",")):
            try:
                float(value)
            except ValueError:
                return r, c
    return len(rows), 0


def integrate_root(frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World root rotation (T, 3, 3) and position (T, 3) [release units] from the per-frame root deltas."""
    delta_rot = expmap_to_matrix(-frames[:, 3:6])  # column-vector convention
    rot = np.empty((len(frames), 3, 3))
    pos = np.empty((len(frames), 3))
    current_rot, current_pos = np.eye(3), np.zeros(3)
    for t in range(len(frames)):  # a running product; inherently sequential, cheap (T × 3×3)
        current_pos = current_pos + current_rot @ frames[t, 0:3]
        current_rot = current_rot @ delta_rot[t]
        rot[t], pos[t] = current_rot, current_pos
    return rot, pos


def expmap_to_positions(
    frames: np.ndarray,
    skeleton: Skeleton,
    frame: Frame = "benchmark",
    unit_m: float = 1e-3,
    root_deltas: bool = True,
) -> np.ndarray:
    """Joint positions (T, J, 3) [m] from release rows (T, 3 + 3 J).

    Args:
        frames: rows as read by :func:`read_expmap_file`.
        skeleton: the release's full skeleton (all joints).
        frame: "benchmark" zeroes the root triples; "world" integrates them.
        unit_m: metres per release length unit of the root translation (mm → 1e-3).
        root_deltas: the root triples are per-frame deltas (Human3.6M) rather than absolute (CMU).
    """
    if frame not in FRAMES:
        raise ValueError(f"unknown frame {frame!r}; expected one of {', '.join(FRAMES)}")
    num_joints = skeleton.num_joints
    if frames.shape[1] != 3 + 3 * num_joints:
        raise DataError(f"rows have {frames.shape[1]} values; skeleton {skeleton.name!r} needs {3 + 3 * num_joints}")
    local = expmap_to_matrix(-frames[:, 3:].reshape(-1, num_joints, 3))  # (T, J, 3, 3)
    if frame == "benchmark":
        local[:, 0] = np.eye(3)
        return fk(skeleton, local)
    if root_deltas:
        root_rot, root_pos = integrate_root(frames)
    else:
        root_rot, root_pos = local[:, 0], frames[:, 0:3]
    local[:, 0] = root_rot
    return fk(skeleton, local, root_pos * unit_m)


def check_selection(dataset: str, split: str, splits, actions, all_actions) -> tuple[str, ...]:
    """Validate a split name and an action subset (None = all); errors list the valid names."""
    if split not in splits:
        raise ValueError(f"unknown split {split!r}; expected one of {', '.join(splits)}")
    actions = tuple(all_actions) if actions is None else tuple(actions)
    unknown = [a for a in actions if a not in all_actions]
    if unknown:
        raise ValueError(f"unknown {dataset} action(s) {unknown}; expected some of {', '.join(all_actions)}")
    return actions


def warn_missing(path: Path, what: str) -> None:
    """A missing take is a warning that names it, never a silent skip."""
    warnings.warn(f"{path}: missing {what}; skipped", stacklevel=3)
