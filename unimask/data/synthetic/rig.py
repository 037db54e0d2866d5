"""The Human3.6M rig the generators pose: its limbs, the rest posture, and turning a motion description
into local rotations."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from unimask.data.synthetic._common import (
    _KNEE_REF,
    _SIDE_SIGN,
    _SIDES,
    ANKLE_HEIGHT,
    _bone_frame,
    _rotate,
    _rx,
    _transpose,
    _two_link,
    _unit,
    _wobble,
    _ypr,
)
from unimask.skeleton import Skeleton, fk, h36m_skeleton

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
