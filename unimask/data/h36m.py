"""Human3.6M, exponential-map release: ``<root>/S<k>/<action>_<subaction>.txt`` at 50 Hz, 99 values per row."""

from __future__ import annotations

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
from unimask.skeleton import h36m_skeleton

__all__ = ["ACTIONS", "SPLITS", "RECORDED_FPS", "load_sequence", "load_split"]

ACTIONS = (
    "walking", "eating", "smoking", "discussion", "directions", "greeting", "phoning", "posing", "purchases",
    "sitting", "sittingdown", "takingphoto", "waiting", "walkingdog", "walkingtogether",
)
SPLITS = {"train": ("S1", "S6", "S7", "S8", "S9"), "val": ("S11",), "test": ("S5",)}
SUBACTIONS = (1, 2)
RECORDED_FPS = 50.0
VALUES_PER_ROW = 99


def load_sequence(path: str | Path, *, sample_rate: int = 2, frame: Frame = "benchmark", phase: int = 0) -> Sequence:
    """One file as positions [m] of the 32 joints, downsampled by ``sample_rate`` (2: 50 → 25 Hz) from
    recorded frame ``phase`` on (the protocols use phase 0; phase 1 gives the frames in between)."""
    return _load_phases(path, sample_rate, frame, (phase,))[0]


def _load_phases(path: str | Path, sample_rate: int, frame: Frame, phases: tuple[int, ...]) -> list[Sequence]:
    """One sequence per phase of one file, read and converted once."""
    path = Path(path)
    for phase in phases:
        if not 0 <= phase < sample_rate:
            raise ValueError(f"phase must be in 0 .. {sample_rate - 1}, got {phase}")
    action, _, sub = path.stem.rpartition("_")
    if not action or not sub.isdigit():  # e.g. a stray "walking_1 copy.txt"
        raise DataError(f"{path}: file name should be <action>_<n>.txt")
    rows = read_expmap_file(path, VALUES_PER_ROW)
    # Integrate the root at the recorded rate, then downsample, so the world trajectory is exact.
    positions = expmap_to_positions(rows, h36m_skeleton(32), frame)
    return [Sequence(path.parent.name, action, int(sub), positions[p::sample_rate], RECORDED_FPS / sample_rate,
                     frame, path) for p in phases]


def load_split(
    root: str | Path,
    split: str,
    *,
    actions: tuple[str, ...] | None = None,
    sample_rate: int = 2,
    frame: Frame = "benchmark",
    phases: tuple[int, ...] = (0,),
) -> list[Sequence]:
    """All takes of a split's subjects (each downsampling phase of each, see ``load_sequence``); missing
    takes are warned about by name.

    Raises:
        DataError: the folder does not exist or holds none of the split's files.
    """
    root = Path(root).expanduser()
    actions = check_selection("Human3.6M", split, SPLITS, actions, ACTIONS)
    if not root.is_dir():
        raise DataError(f"{root}: no such folder; expected the exp-map release with S1, S5, ... inside")
    sequences = []
    for subject in SPLITS[split]:
        for action in actions:
            for sub in SUBACTIONS:
                path = root / subject / f"{action}_{sub}.txt"
                if path.is_file():
                    sequences += _load_phases(path, sample_rate, frame, phases)
                else:
                    warn_missing(path, f"take {subject}/{action}_{sub}")
    if not sequences:
        raise DataError(
            f"{root}: no Human3.6M files for split {split!r} (expected e.g. {root / SPLITS[split][0] / 'walking_1.txt'})"
        )
    return sequences
