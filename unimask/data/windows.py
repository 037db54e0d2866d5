"""Window sampling, one module for training and evaluation alike.

Test windows follow the published protocols (PROTOCOLS.md). A protocol window starts at ``i`` and holds
``context + predicted`` frames; the first predicted frame is ``i + context`` (context = 50, as for
50-frame-input methods). A model that observes fewer frames takes the last ones of the context, so every
method is scored on the same targets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from numpy.lib.stride_tricks import sliding_window_view

from unimask.data.expmap import DataError, Sequence
from unimask.skeleton import Skeleton

__all__ = [
    "PROTOCOL_CONTEXT",
    "ProtocolWindows",
    "h36m_test_starts",
    "cmu_test_starts",
    "protocol_windows",
    "sliding_windows",
    "training_windows",
    "WindowSource",
]

PROTOCOL_CONTEXT = 50  # frames before the first predicted frame in a protocol window
PROTOCOL_SEED = 1234567890


@dataclass(frozen=True)
class ProtocolWindows:
    """Test windows of one action.

    Attributes:
        action: action name.
        starts: (N,) start frame of each window; (N,) take number of each.
        windows: (N, length, J, 3) positions [m].
    """

    action: str
    starts: np.ndarray
    takes: np.ndarray
    windows: np.ndarray


def h36m_test_starts(num_frames_1: int, num_frames_2: int, per_take: int = 128) -> tuple[np.ndarray, np.ndarray]:
    """Window starts for subactions 1 and 2 of one S5 action (frames at 25 Hz).

    One generator, reseeded per action, draws alternately for take 1 and take 2.
    """
    rng = np.random.RandomState(PROTOCOL_SEED)
    starts_1, starts_2 = np.empty(per_take, int), np.empty(per_take, int)
    for k in range(per_take):
        starts_1[k] = rng.randint(16, num_frames_1 - 150)
        starts_2[k] = rng.randint(16, num_frames_2 - 150)
    return starts_1, starts_2


def h36m_single_take_starts(num_frames: int, per_take: int = 128) -> np.ndarray:
    """Starts for an action with only one take available: the draws that take would get in the pair."""
    rng = np.random.RandomState(PROTOCOL_SEED)
    starts = np.empty(per_take, int)
    for k in range(per_take):
        starts[k] = rng.randint(16, num_frames - 150)
        rng.randint(16, num_frames - 150)  # keep the stream aligned with the two-take protocol
    return starts


def cmu_test_starts(num_frames: int, length: int = 75, per_take: int = 8) -> np.ndarray:
    """CMU: per take, a generator seeded afresh draws ``per_take`` starts in [0, T - length)."""
    rng = np.random.RandomState(PROTOCOL_SEED)
    return np.array([rng.randint(0, num_frames - length) for _ in range(per_take)], dtype=int)


def protocol_windows(dataset: str, sequences: list[Sequence], length: int) -> list[ProtocolWindows]:
    """Test windows per action, in the order the actions first appear.

    Args:
        dataset: "h36m" or "cmu".
        sequences: the test split, benchmark frame.
        length: frames per window from the window start (75 for 50 context + 25 predicted).
    """
    by_action: dict[str, list[Sequence]] = {}
    for seq in sequences:
        by_action.setdefault(seq.action, []).append(seq)
    result = []
    for action, takes in by_action.items():
        pairs = _starts_for(dataset, takes, length)
        windows = np.stack([take.positions[s : s + length] for take, s in pairs])
        result.append(ProtocolWindows(action, np.array([s for _, s in pairs]),
                                      np.array([t.subaction for t, _ in pairs]), windows))
    return result


def _starts_for(dataset: str, takes: list[Sequence], length: int) -> list[tuple[Sequence, int]]:
    for take in takes:
        if take.num_frames < length + (150 if dataset == "h36m" else 0):
            raise DataError(f"{take.path}: {take.num_frames} frames is too short for a protocol window")
    if dataset == "cmu":
        return [(t, int(s)) for t in takes for s in cmu_test_starts(t.num_frames, length)]
    if dataset != "h36m":
        raise ValueError(f"unknown dataset {dataset!r}; expected h36m or cmu")
    takes = sorted(takes, key=lambda t: t.subaction)
    if len(takes) == 2:
        s1, s2 = h36m_test_starts(takes[0].num_frames, takes[1].num_frames)
        return [(takes[0], int(s)) for s in s1] + [(takes[1], int(s)) for s in s2]
    if takes[0].subaction == 1:
        return [(takes[0], int(s)) for s in h36m_single_take_starts(takes[0].num_frames)]
    # Only take 2: its draws are the second of each pair; the first draw's range is unknown, so
    # use the take's own length for it (documented approximation, see PROTOCOLS.md).
    _, s2 = h36m_test_starts(takes[0].num_frames, takes[0].num_frames)
    return [(takes[0], int(s)) for s in s2]


def sliding_windows(positions: np.ndarray, length: int, stride: int = 1) -> np.ndarray:
    """All windows of a (T, J, C) array as a read-only view (N, length, J, C); no copy."""
    if positions.shape[0] < length:
        return np.empty((0, length) + positions.shape[1:], positions.dtype)
    view = sliding_window_view(positions, length, axis=0)  # (N, J, C, length)
    return np.moveaxis(view, -1, 1)[::stride]


def training_windows(sequences: list[Sequence], length: int, stride: int = 1, joints=None) -> np.ndarray:
    """Every window of every sequence, stacked into one float32 array (N, length, J, 3)."""
    parts = []
    for seq in sequences:
        pos = seq.positions if joints is None else seq.positions[:, list(joints)]
        parts.append(sliding_windows(pos.astype(np.float32), length, stride))
    return np.concatenate(parts) if parts else np.empty((0, length, 0, 3), np.float32)


@dataclass
class WindowSource:
    """Frames of many sequences concatenated, and the starts of every valid window (no copies per window).

    Attributes:
        frames: (F, J, 3) float32 positions [m] of the predicted joints.
        starts: (N,) int64 indices into ``frames`` where a full window begins.
    """

    frames: torch.Tensor
    starts: torch.Tensor

    @classmethod
    def from_sequences(cls, sequences: list[Sequence], skeleton: Skeleton, window: int, stride: int) -> WindowSource:
        frames, starts, offset = [], [], 0
        for seq in sequences:
            n = seq.num_frames
            frames.append(seq.positions[:, list(skeleton.predicted)].astype(np.float32))
            if n >= window:
                starts.append(offset + np.arange(0, n - window + 1, stride))
            offset += n
        if not starts:
            raise DataError(f"no sequence is at least {window} frames long")
        return cls(torch.from_numpy(np.concatenate(frames)), torch.from_numpy(np.concatenate(starts)).long())

    def sample(self, count: int, window: int, generator: torch.Generator) -> torch.Tensor:
        """(count, T, J, 3) windows drawn uniformly."""
        pick = self.starts[torch.randint(len(self.starts), (count,), generator=generator)]
        return self.frames[pick[:, None] + torch.arange(window)]
