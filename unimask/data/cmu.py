"""CMU-Mocap, exponential-map release: ``<root>/{train,test}/<action>/<action>_<n>.txt``, 117 values per row."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

from unimask.data.expmap import (
    DataError,
    Frame,
    Sequence,
    check_selection,
    expmap_to_positions,
    read_expmap_file,
    warn_missing,
)
from unimask.skeleton import cmu_skeleton

__all__ = ["ACTIONS", "SPLITS", "load_sequence", "load_split"]

ACTIONS = (
    "basketball", "basketball_signal", "directing_traffic", "jumping", "running", "soccer", "walking", "washwindow",
)
SPLITS = {"train": "train", "test": "test"}
RECORDED_FPS = 50.0  # as in the benchmark code, which downsamples by 2 to 25 Hz
UNIT_M = 0.07  # the release's length unit: the benchmark scales its unit offsets by 70 to get mm
VALUES_PER_ROW = 117
_TAKE = re.compile(r"^(?P<action>.+)_(?P<n>\d+)$")


def load_sequence(path: str | Path, *, sample_rate: int = 2, frame: Frame = "benchmark") -> Sequence:
    """One file as positions [m] of the 38 joints, downsampled by ``sample_rate``."""
    path = Path(path)
    match = _TAKE.match(path.stem)
    if match is None:
        raise DataError(f"{path}: file name should be <action>_<n>.txt")
    rows = read_expmap_file(path, VALUES_PER_ROW)
    positions = expmap_to_positions(rows, cmu_skeleton(38), frame, unit_m=UNIT_M, root_deltas=False)[::sample_rate]
    return Sequence(path.parent.parent.name, match["action"], int(match["n"]), positions,
                    RECORDED_FPS / sample_rate, frame, path)


def load_split(
    root: str | Path,
    split: str,
    *,
    actions: tuple[str, ...] | None = None,
    sample_rate: int = 2,
    frame: Frame = "benchmark",
) -> list[Sequence]:
    """All takes found under ``root/<split>/<action>/``, sorted by action and take number; an action with no
    takes is warned about by name, and so is a file there not named ``<action>_<n>.txt`` (e.g. a stray copy),
    which is skipped."""
    root = Path(root).expanduser()
    actions = check_selection("CMU", split, SPLITS, actions, ACTIONS)
    folder = root / SPLITS[split]
    if not folder.is_dir():
        raise DataError(f"{folder}: no such folder; expected the CMU exp-map release with train/ and test/")
    sequences = []
    for action in actions:
        files = _takes(folder / action, action)
        if not files:
            warn_missing(folder / action, f"action {action!r} (no {action}_<n>.txt takes)")
        sequences += [load_sequence(p, sample_rate=sample_rate, frame=frame) for p in files]
    if not sequences:
        raise DataError(f"{folder}: no CMU files (expected e.g. {folder / 'walking' / 'walking_1.txt'})")
    return sequences


def _takes(folder: Path, action: str) -> list[Path]:
    """The take files of one action folder in take order; other ``*.txt`` files there are warned about."""
    takes = []
    for path in sorted(folder.glob("*.txt")):
        match = _TAKE.match(path.stem)
        if match is None or match["action"] != action:
            warnings.warn(f"{path}: not a take of {action!r} (expected {action}_<n>.txt); skipped", stacklevel=3)
            continue
        takes.append((int(match["n"]), path))
    return [path for _, path in sorted(takes)]
