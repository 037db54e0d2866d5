"""Walking: the gait, the feet's tracks, the trunk."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from unimask.data.synthetic._common import (
    _MAX_BOB,
    _PITCH_RETURN,
    _SIDE_SIGN,
    _SIDES,
    _UP,
    _WALK_SPEEDS,
    ANKLE_HEIGHT,
    _bump,
    _frame_times,
    _rotate,
    _ypr,
)
from unimask.data.synthetic.clip import Clip
from unimask.data.synthetic.rig import _assemble, _clavicle, _Motion, _Posture, _rest_arm, _rest_pitch, _Rig

# --- Walking ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Gait:
    """A steady straight gait along +z. Leg phases are in cycles; 0 = initial contact of that foot."""

    speed: float  # [m/s]
    frequency: float  # strides per second [Hz]
    phase: float  # left-leg phase at t = 0 [cycles]
    stance: float  # stance fraction of the cycle
    heel_off: float  # phase at which the heel starts to rise
    push_pitch: float  # extra foot pitch at toe-off [rad]
    lift: float  # extra ankle lift at mid-swing [m]
    width: float  # ankle distance from the midline [m]
    toe_out: float  # foot yaw away from the midline [rad]
    rest_pitch: float  # foot pitch when flat [rad]
    toe_length: float  # ankle → toe base [m]

    @property
    def front(self) -> float:
        """Ankle ahead of the hip at initial contact [m]: 40 % of the hip's travel over the stance."""
        return 0.4 * self.speed * self.stance / self.frequency

    @property
    def midstance(self) -> float:
        """Leg phase at which the planted ankle passes under the hip [cycles]."""
        return self.front * self.frequency / self.speed

    def leg_phase(self, t: np.ndarray, side: str) -> np.ndarray:
        return self.frequency * t + self.phase + (0.0 if side == "left" else 0.5)


def _draw_gait(rig: _Rig, speed: float, posture: _Posture, rng: np.random.Generator) -> _Gait:
    """Gait parameters: stride frequency grows with speed (f = 0.9 Hz · (v / 1.2 m/s)^0.4), seeded details."""
    frequency = 0.9 * (speed / 1.2) ** 0.4 * rng.uniform(0.95, 1.05)
    return _Gait(
        speed=speed,
        frequency=frequency,
        phase=rng.uniform(0.0, 1.0),
        stance=0.6,
        heel_off=0.35,
        push_pitch=math.radians(rng.uniform(25.0, 35.0)),
        lift=rng.uniform(0.05, 0.08),
        width=rng.uniform(0.08, 0.11),
        toe_out=posture.toe_out,
        rest_pitch=_rest_pitch(rig),
        toe_length=rig.toe_length,
    )


def _quintic(
    p0: np.ndarray, v0: np.ndarray, a0: np.ndarray, p1: np.ndarray, tau: np.ndarray, span: float
) -> np.ndarray:
    """Quintic Hermite from (position, velocity, acceleration) = (p0, v0, a0) to (p1, 0, 0) over ``span`` [s].

    ``tau`` (T,) is the fraction of ``span`` elapsed, clipped to [0, 1]; p0, v0, a0, p1 broadcast against
    ``tau[:, None]`` (vectors) or ``tau`` (scalars), in units of position, per second, per second².
    """
    tau = np.clip(tau, 0.0, 1.0)
    if np.ndim(p0) > 1 or np.ndim(p1) > 1:
        tau = tau[:, None]
    t3, t4, t5 = tau**3, tau**4, tau**5
    start = 1.0 - 10.0 * t3 + 15.0 * t4 - 6.0 * t5
    slope = tau - 6.0 * t3 + 8.0 * t4 - 3.0 * t5
    curve = 0.5 * (tau**2 - 3.0 * t3 + 3.0 * t4 - t5)
    return start * p0 + slope * span * v0 + curve * span**2 * a0 + (1.0 - start) * p1


def _foot_track(gait: _Gait, t: np.ndarray, side: str) -> tuple[np.ndarray, np.ndarray]:
    """Ankle position (T, 3) [m] and foot pitch (T,) [rad] of one foot.

    Stance: the foot is planted; from ``heel_off`` to toe-off it rolls about the fixed toe base, the pitch
    rising as push · u³. Swing: ankle and pitch leave with the roll's velocity and acceleration and reach the
    next contact at rest (quintic Hermite), the ankle lifted by a smooth bump. Everything is C².
    """
    sign = _SIDE_SIGN[side]
    phase = gait.leg_phase(t, side)
    q = phase - np.floor(phase)  # phase within the current cycle
    contact = (np.floor(phase) - gait.leg_phase(np.zeros(1), side)) / gait.frequency  # this cycle's contact [s]
    yaw = sign * gait.toe_out
    forward = np.array([math.sin(yaw), 0.0, math.cos(yaw)])
    plant = np.stack([np.full_like(t, sign * gait.width), np.full_like(t, ANKLE_HEIGHT), gait.speed * contact], -1)
    plant[:, 2] += gait.front
    toe = plant + gait.toe_length * math.cos(gait.rest_pitch) * forward - ANKLE_HEIGHT * _UP
    u = np.clip((q - gait.heel_off) / (gait.stance - gait.heel_off), 0.0, 1.0)
    stance_pitch = gait.rest_pitch + gait.push_pitch * u**3
    stance_ankle = toe + gait.toe_length * (
        np.sin(stance_pitch)[:, None] * _UP - np.cos(stance_pitch)[:, None] * forward
    )
    tau = (q - gait.stance) / (1.0 - gait.stance)
    next_plant = plant + np.array([0.0, 0.0, gait.speed / gait.frequency])
    swing_ankle, swing_pitch = _swing(gait, toe, forward, next_plant, tau)
    in_stance = q < gait.stance
    return np.where(in_stance[:, None], stance_ankle, swing_ankle), np.where(in_stance, stance_pitch, swing_pitch)


def _swing(
    gait: _Gait, toe: np.ndarray, forward: np.ndarray, next_plant: np.ndarray, tau: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Swing-phase ankle (T, 3) [m] and pitch (T,) [rad] at swing fraction ``tau``, from toe-off at ``toe``."""
    length, roll_time = gait.toe_length, (gait.stance - gait.heel_off) / gait.frequency  # [m], [s]
    # Toe-off: pitch, its rate [rad/s] and acceleration [rad/s²]; the ankle turns about the toe on a circle.
    pitch = gait.rest_pitch + gait.push_pitch
    rate, accel = 3.0 * gait.push_pitch / roll_time, 6.0 * gait.push_pitch / roll_time**2
    radial = math.cos(pitch) * forward - math.sin(pitch) * _UP  # from the ankle towards the toe
    tangent = math.sin(pitch) * forward + math.cos(pitch) * _UP
    position = toe - length * radial
    velocity = length * rate * tangent
    acceleration = length * (accel * tangent + rate**2 * radial)
    swing_time = (1.0 - gait.stance) / gait.frequency  # [s]
    ankle = _quintic(position, velocity, acceleration, next_plant, tau, swing_time)
    ankle += gait.lift * _bump(tau)[:, None] * _UP
    foot_pitch = _quintic(pitch, rate, accel, gait.rest_pitch, tau / _PITCH_RETURN, _PITCH_RETURN * swing_time)
    return ankle, foot_pitch


def _gait_trunk(gait: _Gait, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """Root x/z (T, 3) with y = 0, pelvis rotation and spine locals of the gait (pelvis yaw, list, sway)."""
    cycle = 2.0 * np.pi * (gait.leg_phase(t, "left") - gait.midstance)
    contact = 2.0 * np.pi * gait.leg_phase(t, "left")
    scale = min(1.0, gait.speed / 1.2)
    root = np.stack([0.02 * scale * np.cos(cycle), np.zeros_like(t), gait.speed * t], -1)
    yaw = -math.radians(5.0) * scale * np.cos(contact)  # the swinging leg's hip goes forward with it
    pelvis = _ypr(yaw, math.radians(4.0), math.radians(3.0) * scale * np.cos(cycle))
    lean = math.radians(2.0) + math.radians(3.0) * scale
    spine = [
        _ypr(-1.6 * yaw, lean - math.radians(4.0), -math.radians(3.0) * scale * np.cos(cycle)),  # chest counter-rotates
        _ypr(0.0, 0.0, 0.0),
        _ypr(0.6 * yaw, -0.5 * lean, 0.0),  # the head keeps looking ahead
        _ypr(0.0, 0.0, 0.0),
    ]
    return root, pelvis, spine


def _fit_height(rig: _Rig, gait: _Gait, samples: int = 400) -> tuple[float, float]:
    """Mean root height and bob amplitude [m] that keep both legs within reach over a stride.

    The root bobs twice per stride, highest at mid-stance: y = mean + amplitude · cos(4π(φ - φ_mid)); the
    amplitude (at most :data:`_MAX_BOB`) is the one that allows the highest mean.
    """
    t = np.arange(samples) / (samples * gait.frequency)
    root, pelvis, _ = _gait_trunk(gait, t)
    reach = 0.99 * rig.leg_length  # keeps the knees bent by at least ~16°
    allowed = np.full(samples, np.inf)
    for side in _SIDES:
        ankle, _ = _foot_track(gait, t, side)
        hip = root + _rotate(pelvis, rig.skeleton.offsets[rig.legs[side].root])
        gap = np.hypot(ankle[:, 0] - hip[:, 0], ankle[:, 2] - hip[:, 2])
        allowed = np.minimum(allowed, ankle[:, 1] - hip[:, 1] + np.sqrt(np.maximum(reach**2 - gap**2, 0.0)))
    bob = np.cos(4.0 * np.pi * (gait.leg_phase(t, "left") - gait.midstance))
    amplitudes = np.linspace(0.0, _MAX_BOB, 41)
    means = np.min(allowed - amplitudes[:, None] * bob, axis=1)
    best = int(np.argmax(means))
    return float(means[best]), float(amplitudes[best])


def _walking(rig: _Rig, t: np.ndarray, speed: float, rng: np.random.Generator) -> tuple[_Motion, _Gait]:
    """The walking motion: feet from the gait, root height fitted to the legs, arms swinging."""
    posture = _Posture.draw(rng)
    gait = _draw_gait(rig, speed, posture, rng)
    root, pelvis, spine = _gait_trunk(gait, t)
    mean, amplitude = _fit_height(rig, gait)
    root[:, 1] = mean + amplitude * np.cos(4.0 * np.pi * (gait.leg_phase(t, "left") - gait.midstance))
    ankle, foot = {}, {}
    for side in _SIDES:
        ankle[side], pitch = _foot_track(gait, t, side)
        foot[side] = (np.full(len(t), _SIDE_SIGN[side] * gait.toe_out), pitch)
    clavicle = {s: _clavicle(s, posture.shoulder_drop, np.zeros_like(t)) for s in _SIDES}
    swing = math.radians(rng.uniform(12.0, 18.0)) * min(1.5, speed / 1.2)
    arm = {}
    for side in _SIDES:
        other = "right" if side == "left" else "left"
        forward = np.cos(2.0 * np.pi * gait.leg_phase(t, other))  # 1 when the opposite foot lands
        direction, bend, flex = _rest_arm(side, posture, len(t))
        turn = _ypr(0.0, -(math.radians(3.0) + swing * forward), 0.0)
        arm[side] = (_rotate(turn, direction), _rotate(turn, bend), flex + math.radians(10.0) * (1.0 + forward))
    return _Motion(root, pelvis, spine, clavicle, ankle, foot, arm), gait


def walk(duration: float = 8.0, fps: float = 25.0, speed: float = 1.2, seed: int = 0) -> Clip:
    """A steady straight walk along +z; legs alternate, arms swing in counter-phase.

    Args:
        duration: clip length [s].
        fps: frame rate [Hz].
        speed: walking speed [m/s], 0.2 to 1.6; the root moves forward at exactly this speed.
        seed: seeds the posture and the gait (stride frequency within ±5 %, phase, foot lift, arm swing).

    Returns:
        The clip; ``meta`` holds the stride frequency [Hz] and length [m].
    """
    lo, hi = _WALK_SPEEDS
    if not lo <= speed <= hi:
        raise ValueError(f"walk speed must be within {lo}..{hi} m/s, got {speed}")
    t = _frame_times(duration, fps)
    rig = _Rig.build()
    motion, gait = _walking(rig, t, speed, np.random.default_rng(seed))
    meta = {
        "seed": seed,
        "speed": speed,
        "stride_frequency_hz": gait.frequency,
        "stride_length_m": speed / gait.frequency,
    }
    return Clip("walk", rig.skeleton, fps, _assemble(rig, motion), motion.root_pos, meta=meta)
