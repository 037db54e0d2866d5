"""Built-in synthetic motions on the Human3.6M 32-joint skeleton: the default data that needs no download.

Frame (the skeleton's own, y-up; every clip stays in it): +y up, +z forward (where the toes point at t = 0),
+x to the body's left; right-handed, metres. The ground is the plane y = 0; the origin lies on the ground
beneath the hips at t = 0. A target "in the body frame" is a point of this frame. Consumers with a z-up
world (the MuJoCo testbed) rotate clips themselves.

The identity pose of the Human3.6M tree is not a stance: every arm bone points straight up (+y) from the
neck, the legs hang down (-y) and the feet point forward (+z) with the toes at ankle height. The rest pose
used here therefore rotates the clavicles sideways, hangs the arms by the sides with the elbows slightly
bent, bends the knees a little and pitches each foot so that its toe base touches the ground while the
ankle stays :data:`ANKLE_HEIGHT` above it.

Joint conventions of the generated rotations: knees and elbows are pure hinges about their local +x axis
(``L = Rx(flexion)``, flexion >= 0 [rad]); limbs are posed with analytic two-link IK or with
(bone direction, bend direction, flexion) triples, and the local rotations follow from the global ones.

Every generator draws all its randomness from ``numpy.random.default_rng(seed)`` (same seed, same clip)
and is a function of time, so any frame rate samples the same motion. Smoothness: at 25 Hz and default
parameters, the largest third finite difference of any joint position divided by dt³ stays below
:data:`JERK_LIMIT` [m/s³]: 200 for the standing motions; walking needs 1500, because the swing foot
covers a stride (about 1.3 m) in under half a second and the knee straightens just before contact.
Denser sampling resolves the true peak jerk, which is higher for walking (about 1.8e3 m/s³ at 120 Hz).

Example::

    clip = make_clip("reach_handover", hand="left", fps=50, seed=3)
    wrist_pos = clip.positions()[:, clip.skeleton.index("LeftHand")]  # (T, 3) [m], y-up
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from unimask.data.expmap import Sequence
from unimask.rotations import euler_to_matrix
from unimask.skeleton import Skeleton, fk, h36m_skeleton

__all__ = [
    "ANKLE_HEIGHT",
    "BUILTIN_MOTIONS",
    "JERK_LIMIT",
    "Clip",
    "idle",
    "make_clip",
    "reach_handover",
    "walk",
    "wave",
]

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


@dataclass(frozen=True, eq=False)
class Clip:
    """A motion on a skeleton, in the skeleton's y-up frame (see the module docstring).

    Attributes:
        name: the generator's name ("idle", "walk", ...).
        skeleton: the kinematic tree (Human3.6M, 32 joints).
        fps: frame rate [Hz].
        local_rot: (T, J, 3, 3) local joint rotations (column vectors, as :func:`unimask.skeleton.fk`).
        root_pos: (T, 3) root (hips) position [m]; y is the height above the ground.
        events: named instants [s] from the clip start, e.g. "reach_start" for a handover.
        meta: the generator's parameters and derived facts (seed, hand, target [m], ...).
    """

    name: str
    skeleton: Skeleton
    fps: float
    local_rot: np.ndarray
    root_pos: np.ndarray
    events: dict[str, float] = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"clip {self.name!r}: fps must be a positive number [Hz], got {self.fps}")
        rot = np.array(self.local_rot, dtype=np.float64)
        root = np.array(self.root_pos, dtype=np.float64)
        frames, joints = rot.shape[0] if rot.ndim else 0, self.skeleton.num_joints
        if rot.shape != (frames, joints, 3, 3) or root.shape != (frames, 3):
            raise ValueError(
                f"clip {self.name!r}: local_rot {rot.shape} and root_pos {root.shape}; "
                f"expected (T, {joints}, 3, 3) and (T, 3) with the same T"
            )
        if not (np.isfinite(rot).all() and np.isfinite(root).all()):
            raise ValueError(f"clip {self.name!r}: local_rot and root_pos must be finite")
        for array in (rot, root):
            array.setflags(write=False)
        object.__setattr__(self, "local_rot", rot)
        object.__setattr__(self, "root_pos", root)

    @property
    def num_frames(self) -> int:
        return self.root_pos.shape[0]

    @property
    def duration(self) -> float:
        """Length of the clip [s] (number of frames / fps)."""
        return self.num_frames / self.fps

    def times(self) -> np.ndarray:
        """(T,) frame times [s] from the clip start."""
        return np.arange(self.num_frames) / self.fps

    def positions(self) -> np.ndarray:
        """(T, J, 3) global joint positions [m] by forward kinematics."""
        return fk(self.skeleton, self.local_rot, self.root_pos)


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


# --- The Human3.6M rig -----------------------------------------------------------------------------


@dataclass(frozen=True)
class _Limb:
    """A two-link limb: hip-knee-ankle or shoulder-elbow-wrist (joint indices) and its bone lengths."""

    girdle: int  # Hips / LeftShoulder (clavicle): the parent frame of the limb
    root: int  # LeftUpLeg / LeftArm: hip or shoulder; its rotation orients the upper bone
    middle: int  # LeftLeg / LeftForeArm: knee or elbow, a hinge
    end: int  # LeftFoot / LeftHand: ankle or wrist, the IK target
    lengths: tuple[float, float]  # upper and lower bone lengths [m]
    axis_sign: float  # the bones lie along axis_sign * y in their own frames (+1 arms, -1 legs)


@dataclass(frozen=True)
class _Rig:
    """Index and length facts about the Human3.6M tree that the generators need."""

    skeleton: Skeleton
    legs: dict[str, _Limb]
    arms: dict[str, _Limb]
    toes: dict[str, int]  # LeftToeBase / RightToeBase
    toe_length: float  # ankle → toe base [m]
    spine: tuple[int, ...]  # Spine, Spine1, Neck, Head
    chest: int  # Spine1: the frame the arms are posed in

    @classmethod
    def build(cls) -> _Rig:
        sk = h36m_skeleton(22)
        legs, arms, toes = {}, {}, {}
        for side in _SIDES:
            cap = side.capitalize()
            legs[side] = _limb(sk, ["Hips"] + [f"{cap}{n}" for n in ("UpLeg", "Leg", "Foot")], (0.0, -1.0, 0.0))
            arms[side] = _limb(sk, [f"{cap}{n}" for n in ("Shoulder", "Arm", "ForeArm", "Hand")], (0.0, 1.0, 0.0))
            toes[side] = sk.index(f"{cap}ToeBase")
            _check_axis(sk, toes[side], (0.0, 0.0, 1.0))
            _check_axis(sk, arms[side].root, (0.0, 1.0, 0.0))
        spine = tuple(sk.index(n) for n in ("Spine", "Spine1", "Neck", "Head"))
        return cls(sk, legs, arms, toes, _norm(sk.offsets[toes["left"]]), spine, spine[1])

    @property
    def leg_length(self) -> float:
        return sum(self.legs["left"].lengths)


def _limb(sk: Skeleton, names: list[str], axis: tuple[float, float, float]) -> _Limb:
    """The limb through joints ``names`` (girdle, root, middle, end); both bones must lie along ``axis``."""
    girdle, root, middle, end = (sk.index(n) for n in names)
    for j in (middle, end):
        _check_axis(sk, j, axis)
    lengths = (_norm(sk.offsets[middle]), _norm(sk.offsets[end]))
    return _Limb(girdle, root, middle, end, lengths, axis[1])


def _norm(v: np.ndarray) -> float:
    return float(np.linalg.norm(v))


def _check_axis(sk: Skeleton, joint: int, axis: tuple[float, float, float]) -> None:
    """The generators rely on the Human3.6M rest offsets' directions; say so if a tree differs."""
    unit = sk.offsets[joint] / np.linalg.norm(sk.offsets[joint])
    if not np.allclose(unit, axis, atol=1e-6):
        raise ValueError(f"joint {sk.joint_names[joint]!r}: rest offset {sk.offsets[joint]} is not along {axis}")


def _global_rotations(sk: Skeleton, local_rot: np.ndarray) -> np.ndarray:
    """(T, J, 3, 3) local → global rotations, G_j = G_parent @ L_j."""
    glob = np.empty_like(local_rot)
    for j, p in enumerate(sk.parents):
        glob[:, j] = local_rot[:, j] if p < 0 else glob[:, p] @ local_rot[:, j]
    return glob


# --- Posture and motion description ----------------------------------------------------------------


@dataclass(frozen=True)
class _Posture:
    """Seeded details of the neutral stance."""

    knee_flex: float  # [rad]
    arm_abduction: float  # upper arm away from the body [rad]
    elbow_flex: float  # [rad]
    toe_out: float  # foot yaw away from the midline [rad]
    foot_width: float  # ankle distance from the midline [m]
    shoulder_drop: float  # clavicle below horizontal [rad]

    @classmethod
    def draw(cls, rng: np.random.Generator) -> _Posture:
        return cls(
            knee_flex=math.radians(rng.uniform(8.0, 12.0)),
            arm_abduction=math.radians(rng.uniform(5.0, 10.0)),
            elbow_flex=math.radians(rng.uniform(10.0, 18.0)),
            toe_out=math.radians(rng.uniform(4.0, 9.0)),
            foot_width=rng.uniform(0.11, 0.14),
            shoulder_drop=math.radians(rng.uniform(2.0, 6.0)),
        )


@dataclass
class _Motion:
    """Everything a pose needs, per frame (T frames); turned into local rotations by :func:`_assemble`.

    Arms are given in the chest (Spine1) frame as upper-arm direction, bend direction and elbow flexion.
    """

    root_pos: np.ndarray  # (T, 3) [m]
    pelvis: np.ndarray  # (T, 3, 3) global hips rotation
    spine: list[np.ndarray]  # local rotations of Spine, Spine1, Neck, Head, each (T, 3, 3)
    clavicle: dict[str, np.ndarray]  # (T, 3, 3) local rotation per side
    ankle: dict[str, np.ndarray]  # (T, 3) ankle position per side [m]
    foot: dict[str, tuple[np.ndarray, np.ndarray]]  # (yaw, pitch) per side, each (T,) [rad], see _foot_rotation
    arm: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]  # (direction, bend, flexion) per side


def _clavicle(side: str, drop: float, shrug: np.ndarray) -> np.ndarray:
    """Local clavicle rotation: the +y bone turned sideways, ``drop`` + ``shrug`` [rad] below horizontal."""
    sign = _SIDE_SIGN[side]
    return _ypr(0.0, 0.0, -sign * (np.pi / 2.0 - drop + shrug))


def _rest_arm(side: str, posture: _Posture, frames: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The hanging arm in the chest frame: direction down and slightly out, forearm folding forward."""
    sign = _SIDE_SIGN[side]
    a = posture.arm_abduction
    direction = np.tile([sign * math.sin(a), -math.cos(a), 0.0], (frames, 1))
    bend = np.tile([0.0, 0.0, 1.0], (frames, 1))
    return direction, bend, np.full(frames, posture.elbow_flex)


def _foot_rotation(yaw: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """Global foot rotation: heading ``yaw``, toes ``pitch`` [rad] below horizontal."""
    return _ypr(yaw, pitch, 0.0)


def _rest_pitch(rig: _Rig) -> float:
    """Foot pitch that puts the toe base on the ground with the ankle at :data:`ANKLE_HEIGHT` [rad]."""
    return math.asin(ANKLE_HEIGHT / rig.toe_length)


def _hip_height(rig: _Rig, knee_flex: float, lateral: float) -> float:
    """Root height above the ground for a flat foot, given knee flexion [rad] and hip-ankle lateral gap [m]."""
    a, b = rig.legs["left"].lengths
    reach = math.sqrt(a * a + b * b + 2.0 * a * b * math.cos(knee_flex))
    return ANKLE_HEIGHT + math.sqrt(reach**2 - lateral**2)


def _standing(rig: _Rig, t: np.ndarray, rng: np.random.Generator) -> _Motion:
    """Quiet standing: feet planted, body sway, breathing, small head and arm motion."""
    posture = _Posture.draw(rng)
    frames = len(t)
    hip_x = abs(rig.skeleton.offsets[rig.legs["left"].root, 0])
    height = _hip_height(rig, posture.knee_flex, hip_x - posture.foot_width)
    sway = np.stack(
        [_wobble(rng, t, 0.012, (0.05, 0.3)), _wobble(rng, t, 0.0015, (0.1, 0.4)), _wobble(rng, t, 0.01, (0.05, 0.3))],
        -1,
    )
    root = np.array([0.0, height, 0.0]) + sway
    pelvis = _ypr(
        _wobble(rng, t, 0.03, (0.05, 0.2)), _wobble(rng, t, 0.02, (0.05, 0.3)), _wobble(rng, t, 0.015, (0.05, 0.3))
    )
    breath = np.sin(2.0 * np.pi * rng.uniform(0.2, 0.33) * t + rng.uniform(0, 2 * np.pi))
    spine = [
        _ypr(_wobble(rng, t, 0.02, (0.05, 0.2)), 0.02 + 0.004 * breath, 0.0),
        _ypr(0.0, 0.01 - 0.008 * breath, _wobble(rng, t, 0.01, (0.05, 0.2))),
        _ypr(_wobble(rng, t, 0.06, (0.05, 0.3)), _wobble(rng, t, 0.03, (0.05, 0.3)), 0.0),
        _ypr(_wobble(rng, t, 0.04, (0.05, 0.3)), _wobble(rng, t, 0.03, (0.05, 0.3)), 0.0),
    ]
    clavicle = {s: _clavicle(s, posture.shoulder_drop, 0.01 * breath) for s in _SIDES}
    ankle, foot = {}, {}
    for side in _SIDES:
        sign = _SIDE_SIGN[side]
        ankle[side] = np.tile([sign * posture.foot_width, ANKLE_HEIGHT, 0.0], (frames, 1))
        foot[side] = (np.full(frames, sign * posture.toe_out), np.full(frames, _rest_pitch(rig)))
    arm = {}
    for side in _SIDES:
        direction, bend, flex = _rest_arm(side, posture, frames)
        swing = _ypr(0.0, _wobble(rng, t, 0.03, (0.05, 0.3)), _SIDE_SIGN[side] * _wobble(rng, t, 0.02, (0.05, 0.3)))
        arm[side] = (_rotate(swing, direction), _rotate(swing, bend), flex + _wobble(rng, t, 0.03, (0.05, 0.3)))
    return _Motion(root, pelvis, spine, clavicle, ankle, foot, arm)


# --- Turning a motion description into local rotations ---------------------------------------------


def _assemble(rig: _Rig, motion: _Motion) -> np.ndarray:
    """(T, J, 3, 3) local rotations for ``motion``: trunk, then leg IK to the ankles, then the arms."""
    sk = rig.skeleton
    frames = motion.root_pos.shape[0]
    rot = np.tile(np.eye(3), (frames, sk.num_joints, 1, 1))
    rot[:, 0] = motion.pelvis
    for j, local in zip(rig.spine, motion.spine):
        rot[:, j] = local
    for side in _SIDES:
        rot[:, rig.arms[side].girdle] = motion.clavicle[side]
    glob = _global_rotations(sk, rot)
    pos = fk(sk, rot, motion.root_pos)
    for side in _SIDES:
        _set_leg(rig, rot, glob, pos, side, motion.ankle[side], motion.foot[side])
        direction, bend, flex = motion.arm[side]
        chest = glob[:, rig.chest]
        _set_limb(rot, glob, rig.arms[side], _rotate(chest, direction), _rotate(chest, bend), flex)
    return rot


def _set_limb(
    rot: np.ndarray, glob: np.ndarray, limb: _Limb, direction: np.ndarray, bend: np.ndarray, flex: np.ndarray
) -> np.ndarray:
    """Pose a limb from its global upper-bone ``direction``, ``bend`` and hinge ``flex`` [rad] (all (T, ...)).

    ``glob`` must hold the girdle's global rotation. Returns the lower bone's global rotation (T, 3, 3).
    """
    bend = _unit(bend - np.sum(bend * direction, -1, keepdims=True) * direction)
    upper = _bone_frame(direction, bend, limb.axis_sign)
    rot[:, limb.root] = _transpose(glob[:, limb.girdle]) @ upper
    rot[:, limb.middle] = _rx(flex)
    return upper @ _rx(flex)


def _set_leg(
    rig: _Rig,
    rot: np.ndarray,
    glob: np.ndarray,
    pos: np.ndarray,
    side: str,
    ankle: np.ndarray,
    foot: tuple[np.ndarray, np.ndarray],
) -> None:
    """Leg IK: put the ankle at ``ankle`` (T, 3) [m], knee forward; the foot gets (yaw, pitch) ``foot`` [rad]."""
    leg = rig.legs[side]
    yaw, pitch = foot
    knee_ref = _rotate(glob[:, leg.girdle], _KNEE_REF)
    direction, bend, flex = _two_link(pos[:, leg.root], ankle, leg.lengths, knee_ref, 0.0)
    shank = _set_limb(rot, glob, leg, direction, bend, flex)
    rot[:, leg.end] = _transpose(shank) @ _foot_rotation(yaw, pitch)
    rot[:, rig.toes[side]] = _rx(-pitch)  # the toe segment stays level with the ground


# --- Generators ------------------------------------------------------------------------------------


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


# --- Reach and handover ----------------------------------------------------------------------------


def _handover_events(
    reach_start: float, reach_duration: float, hold: float, retract_duration: float, speed: float
) -> dict[str, float]:
    """Event times [s]; ``speed`` divides the durations of reach, hold and retract (not the onset)."""
    for name, value in (("reach_duration", reach_duration), ("retract_duration", retract_duration), ("speed", speed)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive number, got {value}")
    for name, value in (("reach_start", reach_start), ("hold", hold)):
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be a non-negative number [s], got {value}")
    hold_start = reach_start + reach_duration / speed
    release = hold_start + hold / speed
    return {
        "reach_start": reach_start,
        "hold_start": hold_start,
        "release": release,
        "retract_end": release + retract_duration / speed,
    }


def _draw_target(rng: np.random.Generator, shoulder: np.ndarray, hand: str, arm_length: float) -> np.ndarray:
    """A seeded target [m] in front of the chest: below the shoulder, towards the midline, within reach."""
    sign = _SIDE_SIGN[hand]
    lo, hi = _REACH_LIMITS
    for _ in range(1000):
        offset = np.array([-sign * rng.uniform(0.0, 0.25), -rng.uniform(0.1, 0.3), rng.uniform(0.25, 0.45)])
        if lo + 0.05 <= np.linalg.norm(offset) / arm_length <= hi - 0.05:
            return shoulder + offset
    raise RuntimeError("could not draw a reachable handover target")  # pragma: no cover - the box is mostly valid


def _check_target(target: np.ndarray, shoulder: np.ndarray, hand: str, arm_length: float) -> None:
    """Raise if ``target`` is behind the body or out of the arm's comfortable reach during the hold."""
    if target.shape != (3,) or not np.isfinite(target).all():
        raise ValueError(f"target must be three finite numbers (x, y, z) [m], got {target}")
    if target[2] < _MIN_FORWARD:
        raise ValueError(f"target {target.tolist()} must be in front of the body: z >= {_MIN_FORWARD} m")
    dist = np.linalg.norm(target - shoulder, axis=-1)
    lo, hi = (f * arm_length for f in _REACH_LIMITS)
    if dist.min() < lo or dist.max() > hi:
        raise ValueError(
            f"target {target.tolist()} is {dist.min():.3f}..{dist.max():.3f} m from the {hand} shoulder during "
            f"the hold; reachable: {lo:.3f}..{hi:.3f} m"
        )


def _reach_arm(
    rig: _Rig, rot: np.ndarray, root_pos: np.ndarray, hand: str, target: np.ndarray, s: np.ndarray, swivel: float
) -> None:
    """Move the ``hand`` arm of pose (``rot``, ``root_pos``) to ``target`` by fraction ``s`` (T,) with two-link IK.

    The wrist goes along the straight line from its resting position to the target and the elbow swivel
    from its resting value to ``swivel`` [rad]; at s = 0 the resting arm is reproduced exactly.
    """
    sk = rig.skeleton
    arm = rig.arms[hand]
    glob = _global_rotations(sk, rot)
    pos = fk(sk, rot, root_pos)
    shoulder, elbow, wrist = pos[:, arm.root], pos[:, arm.middle], pos[:, arm.end]
    ref = _rotate(glob[:, rig.chest], _ARM_REF)
    rest_swivel = _swivel_of(shoulder, elbow, wrist, ref)
    turn = np.angle(np.exp(1j * (swivel - rest_swivel)))  # shortest way round
    goal = wrist + s[:, None] * (target - wrist)
    direction, bend, flex = _two_link(shoulder, goal, arm.lengths, ref, rest_swivel + s * turn)
    _set_limb(rot, glob, arm, direction, bend, flex)


def reach_handover(
    target: tuple[float, float, float] | None = None,
    reach_start: float = 1.0,
    reach_duration: float = 1.0,
    hold: float = 1.5,
    retract_duration: float = 1.0,
    hand: str = "right",
    speed: float = 1.0,
    duration: float | None = None,
    fps: float = 25.0,
    seed: int = 0,
    hesitation: float = 0.0,
    hesitation_fraction: float = 0.5,
    withdraw: bool = False,
) -> Clip:
    """Standing, one hand reaches a point in front of the body, holds it (a handover), and returns to rest.

    With ``hesitation`` > 0 the reach stops part-way (``hesitation_fraction`` of the way) for that long, then
    goes on to the target; with ``withdraw`` as well, the hand goes back to rest after the pause and the
    reach starts over (an offer withdrawn and made again). Neither is in the co-training data of the shipped
    checkpoints (:func:`handover_sequences`), so scenarios use them as held-out motion.

    The wrist ("RightHand"/"LeftHand" joint) follows a straight line with minimum-jerk timing, solved by
    analytic two-link IK with a seeded elbow swivel; during the hold it is on the target (exactly, up to the
    IK's precision). The chest leans slightly forward while reaching.

    Args:
        target: (x, y, z) wrist target in the body frame [m] (origin on the ground beneath the hips, y up,
            z forward); None draws one in front of the chest, below the shoulder, within reach.
        reach_start: onset of the reach [s].
        reach_duration: duration of the reach [s] (divided by ``speed``).
        hold: time the hand stays on the target [s] (divided by ``speed``).
        retract_duration: duration of the return to rest [s] (divided by ``speed``).
        hand: "right" or "left".
        speed: time-scale factor; 2 makes reach, hold and retract twice as fast.
        duration: clip length [s]; None ends the clip 1 s after the retract.
        fps: frame rate [Hz].
        seed: seeds the posture, idle motion, lean, elbow swivel and (if ``target`` is None) the target.
        hesitation: pause of the reach part-way [s] (0: none).
        hesitation_fraction: where the pause happens, as a fraction of the way to the target.
        withdraw: after the pause, return to rest and reach again.

    Returns:
        The clip, with events "reach_start", "hold_start", "release", "retract_end" [s] and ``meta`` with
        "hand", "target" [m] and "swivel_deg".
    """
    _check_hand(hand)
    if not (math.isfinite(hesitation) and hesitation >= 0) or not 0.05 <= hesitation_fraction <= 0.95:
        raise ValueError(f"hesitation must be >= 0 [s] and hesitation_fraction in 0.05 .. 0.95, got {hesitation}, "
                         f"{hesitation_fraction}")
    events = _handover_events(reach_start, reach_duration, hold, retract_duration, speed)
    if hesitation > 0:  # the final reach starts later; hold and retract follow it
        delay = hesitation + (2 * hesitation_fraction * reach_duration / speed if withdraw else 0.0)
        events = {"reach_start": reach_start, "hesitation_start": reach_start + hesitation_fraction * reach_duration
                  / speed, **{k: v + delay for k, v in events.items() if k != "reach_start"}}
    duration = events["retract_end"] + 1.0 if duration is None else duration
    t = _frame_times(duration, fps)
    if duration < events["retract_end"]:
        raise ValueError(f"duration {duration} s ends before the retract does ({events['retract_end']:g} s)")
    # Probe instants across the hold, appended to the frames, judge reach independently of fps.
    times = np.concatenate([t, np.linspace(events["hold_start"], events["release"], _HOLD_PROBES)])
    rng = np.random.default_rng(seed)
    rig = _Rig.build()
    motion = _standing(rig, times, rng)
    s = _reach_fraction(times, events, reach_duration / speed, hesitation, hesitation_fraction, withdraw) - \
        _min_jerk((times - events["release"]) / (retract_duration / speed))
    motion.spine[0] = motion.spine[0] @ _ypr(0.0, math.radians(rng.uniform(3.0, 6.0)) * s, 0.0)  # lean forward
    swivel = _SIDE_SIGN[hand] * math.radians(rng.uniform(15.0, 35.0))
    rot = _assemble(rig, motion)
    frames = len(t)
    goal = _handover_target(rig, rot[frames:], motion.root_pos[frames:], hand, target, rng)
    rot, root = rot[:frames], motion.root_pos[:frames]
    _reach_arm(rig, rot, root, hand, goal, s[:frames], swivel)
    meta = {
        "seed": seed,
        "hand": hand,
        "target": goal.tolist(),
        "swivel_deg": math.degrees(abs(swivel)),
        "speed": speed,
        "hesitation": hesitation,
        "withdraw": withdraw,
    }
    return Clip("reach_handover", rig.skeleton, fps, rot, root, events, meta)


def _reach_fraction(times: np.ndarray, events: dict[str, float], reach_s: float, hesitation: float,
                    fraction: float, withdraw: bool) -> np.ndarray:
    """(T,) fraction of the way from rest to the target, up to the hold: one minimum-jerk reach, or a reach
    that pauses at ``fraction`` for ``hesitation`` s and goes on (or, ``withdraw``, goes back and starts over)."""
    start = events["reach_start"]
    if hesitation <= 0:
        return _min_jerk((times - start) / reach_s)
    part = fraction * reach_s
    first = fraction * _min_jerk((times - start) / part)
    resume = start + part + hesitation
    if withdraw:
        back = fraction * _min_jerk((times - resume) / part)
        return first - back + _min_jerk((times - (resume + part)) / reach_s)
    return first + (1.0 - fraction) * _min_jerk((times - resume) / ((1.0 - fraction) * reach_s))


def _handover_target(
    rig: _Rig,
    rot: np.ndarray,
    root_pos: np.ndarray,
    hand: str,
    target: tuple[float, float, float] | None,
    rng: np.random.Generator,
) -> np.ndarray:
    """The given target, or a drawn one, checked against the shoulder in the hold poses (``rot``, ``root_pos``).

    Returns:
        (3,) target [m].
    """
    arm = rig.arms[hand]
    shoulder = fk(rig.skeleton, rot, root_pos)[:, arm.root]
    length = sum(arm.lengths)
    if target is None:
        point = _draw_target(rng, shoulder.mean(0), hand, length)
    else:
        point = np.asarray(target, dtype=np.float64)
    _check_target(point, shoulder, hand, length)
    return point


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
