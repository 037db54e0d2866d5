"""The standing motions: idle and wave."""

from __future__ import annotations

import math

import numpy as np

from unimask.data.synthetic._common import (
    _SIDE_SIGN,
    _WAVE_MARGIN,
    _WAVE_RAISE,
    _WAVE_RAMP,
    _check_hand,
    _frame_times,
    _min_jerk,
    _unit,
)
from unimask.data.synthetic.clip import Clip
from unimask.data.synthetic.rig import _assemble, _Rig, _standing

# --- Generators ------------------------------------------------------------------------------------


def idle(duration: float = 8.0, fps: float = 25.0, seed: int = 0) -> Clip:
    """Quiet standing with breathing, body sway and small head and arm motion.

    Args:
        duration: clip length [s].
        fps: frame rate [Hz].
        seed: seeds every random choice (posture, sway frequencies and phases).

    Returns:
        The clip; feet stay planted with the toe bases on the ground.
    """
    t = _frame_times(duration, fps)
    rig = _Rig.build()
    motion = _standing(rig, t, np.random.default_rng(seed))
    return Clip("idle", rig.skeleton, fps, _assemble(rig, motion), motion.root_pos, meta={"seed": seed})


def wave(duration: float = 6.0, fps: float = 25.0, hand: str = "right", seed: int = 0) -> Clip:
    """Standing, one hand raised beside the head and waved side to side (elbow oscillating).

    Timeline: raise from 0.5 s over 1.2 s, wave (the swing fades in and out over 0.6 s), lower over 1.2 s
    ending 0.5 s before the clip ends.

    Args:
        duration: clip length [s], at least 4.6 s.
        fps: frame rate [Hz].
        hand: "right" or "left".
        seed: seeds the posture, the idle motion and the wave (frequency, amplitude, arm elevation).

    Returns:
        The clip, with events "raise_start", "wave_start", "wave_end", "lower_end" [s].
    """
    _check_hand(hand)
    shortest = 2.0 * (_WAVE_MARGIN + _WAVE_RAISE + _WAVE_RAMP)
    if duration < shortest:
        raise ValueError(f"wave needs duration >= {shortest:g} s (rest, raise, wave, lower, rest), got {duration}")
    t = _frame_times(duration, fps)
    rng = np.random.default_rng(seed)
    rig = _Rig.build()
    motion = _standing(rig, t, rng)
    events = {
        "raise_start": _WAVE_MARGIN,
        "wave_start": _WAVE_MARGIN + _WAVE_RAISE,
        "wave_end": duration - _WAVE_MARGIN - _WAVE_RAISE,
        "lower_end": duration - _WAVE_MARGIN,
    }
    up = _min_jerk((t - events["raise_start"]) / _WAVE_RAISE) - _min_jerk((t - events["wave_end"]) / _WAVE_RAISE)
    waving = _min_jerk((t - events["wave_start"]) / _WAVE_RAMP) - _min_jerk(
        (t - events["wave_end"] + _WAVE_RAMP) / _WAVE_RAMP
    )
    arm, facts = _wave_arm(motion.arm[hand], hand, t - events["wave_start"], up, waving, rng)
    motion.arm[hand] = arm
    meta = {"seed": seed, "hand": hand, **facts}
    return Clip("wave", rig.skeleton, fps, _assemble(rig, motion), motion.root_pos, events, meta)


def _wave_arm(
    rest: tuple[np.ndarray, np.ndarray, np.ndarray],
    hand: str,
    t: np.ndarray,
    up: np.ndarray,
    waving: np.ndarray,
    rng: np.random.Generator,
) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], dict]:
    """Blend the resting arm into the raised one by ``up`` and swing the forearm by ``waving``.

    Args:
        rest: the resting arm (direction, bend, flexion) in the chest frame.
        hand: "right" or "left".
        t: (T,) time since the wave started [s].
        up: (T,) blend weight, 0 = resting arm, 1 = raised.
        waving: (T,) weight of the elbow swing, 0 = still, 1 = full amplitude.
        rng: draws elevation, frequency and amplitude.

    Returns:
        The arm (direction, bend, flexion [rad]) in the chest frame, and the wave's facts for ``meta``.
    """
    sign = _SIDE_SIGN[hand]
    elevation = math.radians(rng.uniform(0.0, 15.0))  # upper arm above horizontal
    forward = math.radians(rng.uniform(10.0, 30.0))  # upper arm ahead of the frontal plane
    frequency = rng.uniform(1.1, 1.5)  # [Hz]
    amplitude = math.radians(rng.uniform(15.0, 22.0))  # elbow swing [rad]
    flex_mid = math.radians(rng.uniform(80.0, 95.0))
    raised = np.array(
        [sign * math.cos(elevation) * math.cos(forward), math.sin(elevation), math.cos(elevation) * math.sin(forward)]
    )
    upward = _unit(np.array([0.0, 1.0, 0.0]) - raised[1] * raised)  # the forearm folds up
    rest_dir, rest_bend, rest_flex = rest
    direction = _slerp_dir(rest_dir, np.broadcast_to(raised, rest_dir.shape), up)
    bend = _unit((1.0 - up)[:, None] * rest_bend + up[:, None] * upward)
    swing = amplitude * np.sin(2.0 * np.pi * frequency * t) * waving
    flex = (1.0 - up) * rest_flex + up * flex_mid + swing
    facts = {"frequency_hz": frequency, "amplitude_deg": math.degrees(amplitude)}
    return (direction, bend, flex), facts


def _slerp_dir(a: np.ndarray, b: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Great-circle interpolation of unit vectors (T, 3) at fractions s (T,)."""
    omega = np.arccos(np.clip(np.sum(a * b, -1), -1.0, 1.0))[:, None]
    safe = np.maximum(np.sin(omega), 1e-9)
    s = s[:, None]
    out = (np.sin((1.0 - s) * omega) * a + np.sin(s * omega) * b) / safe
    return np.where(omega < 1e-6, a, out)
