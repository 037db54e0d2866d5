"""The real handover takes (:mod:`unimask.data.dynamic_handover`) as motion to train and score predictors on.

Each person of a take is fitted onto the Human3.6M tree with their own bone lengths (the giver with standing
legs, as the testbed replays them), turned into joint positions by forward kinematics and resampled from the
dataset's 30 Hz to the predictors' 25 Hz by linear interpolation. Positions keep the take's world placement
(the receiver walks in), in the skeleton's y-up frame, so they are ``frame = "world"`` sequences.

Fitting costs about half a second per person, so the positions of each fitted person are kept in a cache
folder (:func:`cache_dir`), keyed by the file's name, size and modification time and :data:`FIT_VERSION`; a
changed file or fit is fitted again. The data's authors state no licence: the cache holds derived motion of
their files, kept where the user's own caches are, never in the repository.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from unimask.data.dynamic_handover import FPS, read_take, split_files, take_clip
from unimask.data.expmap import Sequence
from unimask.data.windows import PROTOCOL_CONTEXT, ProtocolWindows
from unimask.fileio import atomic_write
from unimask.skeleton import fk

__all__ = ["FIT_VERSION", "ROLES", "cache_dir", "handover_sequences", "handover_windows", "person_positions"]

ROLES = ("giver", "receiver")
FIT_VERSION = 1  # raise when fit_person or the standing legs change, so cached positions are fitted again
WINDOW_STRIDE = 5  # [frames at 25 Hz] between scored forecast origins: 0.2 s, about 20 per person and take


def cache_dir() -> Path:
    """``$UNIMASK_CACHE``, else ``$XDG_CACHE_HOME/unimask``, else ``~/.cache/unimask``."""
    if os.environ.get("UNIMASK_CACHE"):
        return Path(os.environ["UNIMASK_CACHE"]).expanduser()
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache").expanduser() / "unimask"


def person_positions(path: str | Path, role: str) -> np.ndarray:
    """(T, 32, 3) float32 joint positions [m] of one person of a take at the dataset's 30 Hz, skeleton frame;
    fitted once and then read from the cache."""
    path = Path(path)
    info = path.stat()
    cached = cache_dir() / "dynamic_handover" / f"{path.stem}_{role}_{info.st_size}_{info.st_mtime_ns}_v{FIT_VERSION}.npy"
    if cached.is_file():
        return np.load(cached)
    fit = take_clip(read_take(path), role)
    positions = fk(fit.skeleton, fit.clip.local_rot, fit.clip.root_pos).astype(np.float32)
    atomic_write(cached, lambda tmp: np.save(tmp, positions))
    return positions


def resample(positions: np.ndarray, fps_in: float, fps_out: float) -> np.ndarray:
    """(T, J, 3) positions at ``fps_in`` → the frames at ``fps_out`` within the same time span (linear)."""
    t_in = np.arange(len(positions)) / fps_in
    t_out = np.arange(int(np.floor(t_in[-1] * fps_out + 1e-9)) + 1) / fps_out
    flat = positions.reshape(len(positions), -1)
    out = np.stack([np.interp(t_out, t_in, flat[:, k]) for k in range(flat.shape[1])], axis=1)
    return out.reshape(len(t_out), *positions.shape[1:]).astype(positions.dtype)


def handover_sequences(root: str | Path, split: str, roles: tuple[str, ...] = ROLES,
                       fps: float = 25.0) -> list[Sequence]:
    """Every take of ``split`` (see ``dynamic_handover.SPLITS``), one sequence per person and role, at ``fps``.
    ``action`` is the role and ``subaction`` the take's index.

    Raises:
        TakeFileError: an unknown split or role, a missing take, or a file that is not a take.
    """
    from unimask.data.dynamic_handover import TakeFileError

    unknown = [r for r in roles if r not in ROLES]
    if unknown:
        raise TakeFileError(f"unknown role {unknown[0]!r}; expected giver or receiver")
    sequences = []
    for path in split_files(Path(root).expanduser(), split):
        index = int(path.stem.rsplit("_", 1)[1])
        for role in roles:
            positions = resample(person_positions(path, role), FPS, fps)
            sequences.append(Sequence(subject=f"dynamic_handover/{split}", action=role, subaction=index,
                                      positions=positions, fps=fps, frame="world", path=path))
    return sequences


def handover_windows(sequences: list[Sequence], t_obs: int, t_pred: int,
                     stride: int = WINDOW_STRIDE) -> list[ProtocolWindows]:
    """Scored windows per role in the protocol's layout: forecast origins every ``stride`` frames from
    ``t_obs`` on, each window ``PROTOCOL_CONTEXT + t_pred`` frames ending ``t_pred`` after its origin, so that
    the evaluation's slice (the last ``t_obs`` observed frames and the future) applies unchanged. The takes
    are short (about 4 s), so the context frames before a take's start repeat its first frame; the
    evaluation never feeds them (only the last ``t_obs`` observed frames are given)."""
    by_role: dict[str, list] = {}
    for seq in sequences:
        padded = np.concatenate([np.repeat(seq.positions[:1], PROTOCOL_CONTEXT, axis=0), seq.positions])
        for origin in range(t_obs, seq.num_frames - t_pred + 1, stride):
            # Take frame origin - PROTOCOL_CONTEXT + k is padded frame origin + k.
            window = padded[origin : origin + PROTOCOL_CONTEXT + t_pred]
            by_role.setdefault(seq.action, []).append((seq.subaction, origin, window))
    return [ProtocolWindows(role, np.array([o for _, o, _ in rows]), np.array([t for t, _, _ in rows]),
                            np.stack([w for _, _, w in rows]))
            for role, rows in by_role.items()]
