"""Constants and small helpers the synthetic generators share: signals, rotations, two-link limb IK."""

from __future__ import annotations

import math

import numpy as np

from unimask.rotations import euler_to_matrix

ANKLE_HEIGHT = 0.08  # ankle above the ground when the foot stands flat [m]
# Bound on max |third finite difference of joint positions| / dt³ at 25 Hz, default parameters [m/s³].
JERK_LIMIT = {"idle": 200.0, "wave": 200.0, "reach_handover": 200.0, "walk": 1500.0}

_SIDES = ("left", "right")
_SIDE_SIGN = {"left": 1.0, "right": -1.0}  # +x is the body's left
_ARM_REF = np.array([0.0, -1.0, -1.0]) / math.sqrt(2.0)  # elbow reference direction (down-back), chest frame
_KNEE_REF = np.array([0.0, 0.0, 1.0])  # knee reference direction (forward), pelvis frame
_UP = np.array([0.0, 1.0, 0.0])
_MAX_REACH = 0.999  # IK keeps a limb at most this fraction of its full length
_WALK_SPEEDS = (0.2, 1.6)  # supported walking speeds [m/s]
_MAX_BOB = 0.04  # largest vertical bob of the root while walking [m]
_PITCH_RETURN = 0.5  # fraction of the swing in which the foot pitch returns to rest
_WAVE_MARGIN = 0.5  # idle time before raising and after lowering the waving hand [s]
_WAVE_RAISE = 1.2  # time to raise (and to lower) the waving hand [s]
_WAVE_RAMP = 0.6  # time for the elbow swing to reach (and to leave) its full amplitude [s]
_REACH_LIMITS = (0.35, 0.92)  # handover target distance from the shoulder, as a fraction of the arm's length
_HOLD_PROBES = 16  # instants of the hold at which a handover target's reach is checked
_MIN_FORWARD = 0.15  # a handover target must lie at least this far in front of the body (z) [m]


# --- Small signal and rotation helpers -------------------------------------------------------------


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _min_jerk(tau: np.ndarray) -> np.ndarray:
    """Quintic minimum-jerk profile 10τ³ - 15τ⁴ + 6τ⁵, τ clipped to [0, 1]."""
    tau = np.clip(tau, 0.0, 1.0)
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


def _bump(tau: np.ndarray) -> np.ndarray:
    """Smooth lift 64 τ³ (1 - τ)³: 0 at both ends (with two derivatives), 1 at τ = 0.5."""
    tau = np.clip(tau, 0.0, 1.0)
    return 64.0 * tau**3 * (1.0 - tau) ** 3


def _wobble(rng: np.random.Generator, t: np.ndarray, amplitude: float, band: tuple[float, float]) -> np.ndarray:
    """A smooth random signal: three sinusoids with seeded frequencies in ``band`` [Hz], |signal| <= amplitude."""
    freq = rng.uniform(*band, size=3)
    phase = rng.uniform(0.0, 2.0 * np.pi, size=3)
    weight = rng.uniform(0.5, 1.0, size=3)
    weight = weight / weight.sum()
    return amplitude * np.sum(weight * np.sin(2.0 * np.pi * freq * t[:, None] + phase), axis=-1)


def _ypr(yaw: np.ndarray | float, pitch: np.ndarray | float, roll: np.ndarray | float) -> np.ndarray:
    """Ry(yaw) @ Rx(pitch) @ Rz(roll) [rad]; for an upright bone, pitch > 0 leans it forward (+z)."""
    yaw, pitch, roll = np.broadcast_arrays(np.asarray(yaw, float), np.asarray(pitch, float), np.asarray(roll, float))
    return euler_to_matrix(np.stack([yaw, pitch, roll], -1), "yxz")


def _rx(angle: np.ndarray | float) -> np.ndarray:
    return _ypr(0.0, angle, 0.0)


def _rotate(rot: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(..., 3, 3) @ (..., 3) → (..., 3)."""
    return np.einsum("...ij,...j->...i", rot, v)


def _transpose(rot: np.ndarray) -> np.ndarray:
    return np.swapaxes(rot, -1, -2)


# --- Limb kinematics -------------------------------------------------------------------------------


def _bone_frame(direction: np.ndarray, bend: np.ndarray, axis_sign: float) -> np.ndarray:
    """Global rotation of a bone whose child offset lies along ``axis_sign * y`` in its own frame.

    Args:
        direction: (..., 3) unit bone direction.
        bend: (..., 3) unit direction, orthogonal to ``direction``, towards which the next bone folds.
        axis_sign: +1 if the child offset is along +y (Human3.6M arms), -1 if along -y (legs).

    Returns:
        (..., 3, 3) rotation R with R @ (axis_sign * y) = direction; the hinge of the next joint is R's x
        axis, so the next bone ``R @ Rx(flexion)`` folds from ``direction`` towards ``bend``.
    """
    hinge = np.cross(direction, bend)
    return np.stack([hinge, axis_sign * direction, axis_sign * bend], -1)


def _two_link(
    root: np.ndarray, target: np.ndarray, lengths: tuple[float, float], ref: np.ndarray, swivel: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Analytic two-link IK (shoulder-elbow-wrist or hip-knee-ankle).

    The middle joint lies on the circle of solutions around the root→target axis n; ``swivel`` turns it
    right-handedly about n, starting from ``ref`` projected orthogonal to n. Targets beyond
    :data:`_MAX_REACH` of the limb length are approached along n.

    Args:
        root: (T, 3) first joint [m].
        target: (T, 3) end point [m].
        lengths: (upper, lower) bone lengths [m].
        ref: (T, 3) reference direction of the middle joint (must not be parallel to n).
        swivel: (T,) or scalar swivel angle [rad].

    Returns:
        direction (T, 3) of the upper bone, bend (T, 3) towards which the lower bone folds, flexion (T,) [rad].
    """
    a, b = lengths
    delta = target - root
    axis = _unit(delta)
    dist = np.clip(np.linalg.norm(delta, axis=-1), abs(a - b) + 1e-6, _MAX_REACH * (a + b))
    cos_root = np.clip((a * a + dist * dist - b * b) / (2.0 * a * dist), -1.0, 1.0)
    cos_mid = np.clip((a * a + b * b - dist * dist) / (2.0 * a * b), -1.0, 1.0)
    u = _unit(ref - np.sum(ref * axis, -1, keepdims=True) * axis)
    swivel = np.asarray(swivel, dtype=np.float64)[..., None]
    out = np.cos(swivel) * u + np.sin(swivel) * np.cross(axis, u)
    direction = cos_root[:, None] * axis + np.sqrt(1.0 - cos_root**2)[:, None] * out
    bend = np.cross(_unit(np.cross(out, axis)), direction)
    return direction, bend, np.pi - np.arccos(cos_mid)


def _swivel_of(root: np.ndarray, middle: np.ndarray, target: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Inverse of :func:`_two_link`'s swivel: (T,) angle [rad] that puts the middle joint at ``middle``."""
    axis = _unit(target - root)
    u = _unit(ref - np.sum(ref * axis, -1, keepdims=True) * axis)
    out = middle - root
    return np.arctan2(np.sum(np.cross(axis, u) * out, -1), np.sum(u * out, -1))


def _frame_times(duration: float, fps: float) -> np.ndarray:
    """(T,) frame times [s]; errors name the bad value."""
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number [Hz], got {fps}")
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a positive number [s], got {duration}")
    frames = math.floor(duration * fps + 0.5)  # nearest whole number of frames, halves up
    if frames < 2:
        raise ValueError(f"duration {duration} s at {fps} Hz gives {frames} frame(s); need at least 2")
    return np.arange(frames) / fps


def _check_hand(hand: str) -> str:
    if hand not in _SIDES:
        raise ValueError(f"unknown hand {hand!r}; expected one of {', '.join(_SIDES)}")
    return hand
