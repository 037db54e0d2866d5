"""CMU-Mocap, exponential-map release: ``<root>/{train,test}/<action>/<action>_<n>.txt``, 117 values per row."""

from __future__ import annotations

import re
from pathlib import Path

from unimask.data.expmap import DataError, Frame, Sequence, check_selection, expmap_to_positions, read_expmap_file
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
    rows = read_expmap_file(path, VALUES_PER_ROW)
    positions = expmap_to_positions(rows, cmu_skeleton(38), frame, unit_m=UNIT_M, root_deltas=False)[::sample_rate]
    match = _TAKE.match(path.stem)
    if match is None:
        raise DataError(f"{path}: file name should be <action>_<n>.txt")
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
    """All takes found under ``root/<split>/<action>/``, sorted by action and take number."""
    root = Path(root).expanduser()
    actions = check_selection("CMU", split, SPLITS, actions, ACTIONS)
    folder = root / SPLITS[split]
    if not folder.is_dir():
        raise DataError(f"{folder}: no such folder; expected the CMU exp-map release with train/ and test/")
    sequences = []
    for action in actions:
        files = sorted((folder / action).glob(f"{action}_*.txt"), key=lambda p: int(_TAKE.match(p.stem)["n"]))
        sequences += [load_sequence(p, sample_rate=sample_rate, frame=frame) for p in files]
    if not sequences:
        raise DataError(f"{folder}: no CMU files (expected e.g. {folder / 'walking' / 'walking_1.txt'})")
    return sequences
