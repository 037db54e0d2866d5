"""The built-in motions by name, and as dataset sequences (the protocol's windows, training takes)."""

from __future__ import annotations

import inspect
from collections.abc import Callable
from pathlib import Path

import numpy as np

from unimask.data.expmap import Sequence
from unimask.data.synthetic.clip import Clip
from unimask.data.synthetic.reach import reach_handover
from unimask.data.synthetic.standing import idle, wave
from unimask.data.synthetic.walking import walk
from unimask.skeleton import fk

# --- Registry --------------------------------------------------------------------------------------

BUILTIN_MOTIONS: dict[str, Callable[..., Clip]] = {
    "idle": idle,
    "walk": walk,
    "wave": wave,
    "reach_handover": reach_handover,
}


def make_clip(name: str, **kwargs) -> Clip:
    """Build a built-in motion by name; errors list the valid names and keyword arguments.

    Args:
        name: one of :data:`BUILTIN_MOTIONS`.
        **kwargs: the generator's keyword arguments (e.g. ``duration``, ``fps``, ``seed``).

    Returns:
        The generated clip.
    """
    if name not in BUILTIN_MOTIONS:
        raise ValueError(f"unknown motion {name!r}; expected one of {', '.join(BUILTIN_MOTIONS)}")
    generator = BUILTIN_MOTIONS[name]
    valid = list(inspect.signature(generator).parameters)
    unknown = [key for key in kwargs if key not in valid]
    if unknown:
        raise ValueError(
            f"unknown argument(s) {', '.join(map(repr, unknown))} for motion {name!r}; valid: {', '.join(valid)}"
        )
    return generator(**kwargs)


# --- as dataset sequences ----------------------------------------------------------------------------

_PROTOCOL_SECONDS = 12.0  # long enough for the protocol's window draws (T - 150 frames at 25 Hz)


def clip_to_sequence(clip: Clip, frame: str = "benchmark", take: int = 1) -> Sequence:
    """A clip as a dataset :class:`~unimask.data.expmap.Sequence`: "benchmark" zeroes the root (position
    and rotation, as the Human3.6M tables do), "world" keeps the root trajectory."""
    if frame == "benchmark":
        local = clip.local_rot.copy()
        local[:, 0] = np.eye(3)
        positions = fk(clip.skeleton, local)
    elif frame == "world":
        positions = clip.positions()
    else:
        raise ValueError(f"unknown frame {frame!r}; expected benchmark or world")
    return Sequence("synthetic", clip.name, take, positions, clip.fps, frame, Path(f"<builtin:{clip.name}>"))


def _clips(seed: int) -> list[tuple[Clip, int]]:
    """Two seeded takes of each built-in motion, 12 s at 25 Hz."""
    clips = []
    for take in (1, 2):
        s = seed * 10 + take
        rng = np.random.default_rng(s)
        clips += [
            (idle(_PROTOCOL_SECONDS, seed=s), take),
            (walk(_PROTOCOL_SECONDS, speed=float(rng.uniform(0.8, 1.4)), seed=s), take),
            (wave(_PROTOCOL_SECONDS, hand=("right", "left")[take - 1], seed=s), take),
            (reach_handover(reach_start=float(rng.uniform(1.0, 5.0)), hand=("right", "left")[take - 1],
                            duration=_PROTOCOL_SECONDS, seed=s), take),
        ]
    return clips


def benchmark_sequences(seed: int = 0, frame: str = "benchmark") -> list[Sequence]:
    """The built-in evaluation set: two takes per motion."""
    return [clip_to_sequence(clip, frame, take) for clip, take in _clips(seed)]


def training_sequences(frame: str = "benchmark", seed: int = 0, takes: int = 8, handovers: int = 0) -> list[Sequence]:
    """Seeded clips of every motion with varied parameters, for co-training (``takes`` rounds), plus
    ``handovers`` reach-and-handover takes of their own (:func:`handover_sequences`)."""
    rounds = [clip_to_sequence(clip, frame, take) for k in range(takes // 2) for clip, take in _clips(seed + 100 + k)]
    return rounds + handover_sequences(handovers, frame, seed)


def handover_sequences(count: int, frame: str = "benchmark", seed: int = 0) -> list[Sequence]:
    """``count`` short reach-and-handover takes, each with its own onset (0.3–2 s), speed (0.8–1.25), hand
    and target: many reach onsets, which the 12 s protocol clips have one of each. The generator seeds
    start at 1,000,000, away from the small seeds that scenarios use."""
    rng = np.random.default_rng([seed, 31])
    sequences = []
    for i in range(count):
        clip = reach_handover(reach_start=float(rng.uniform(0.3, 2.0)), speed=float(rng.uniform(0.8, 1.25)),
                              hand=("right", "left")[i % 2], seed=1_000_000 + int(rng.integers(1_000_000)))
        sequences.append(clip_to_sequence(clip, frame, take=i + 1))
    return sequences
