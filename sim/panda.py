"""A Franka Emika Panda built with ``mujoco.MjSpec`` from Franka's published kinematics and limits.

Facts used (``../shared/ROBOTS.md``): the modified-DH (Craig) chain, joint position, velocity and torque
limits, the hand on the flange turned −π/4 about z, a parallel gripper of 0 … 0.04 m per finger, the
tool-centre point 0.1034 m beyond the flange. Link masses are the approximate published values; the
collision geometry is capsules along the links and boxes for the hand and finger pads (no meshes).

Names follow MuJoCo Menagerie's Panda (``link0`` … ``link7``, ``hand``, ``left_finger``, ``right_finger``,
joints ``joint1`` … ``joint7``, ``finger_joint1`` / ``finger_joint2``), so a user can swap one for the other.
The gripper is one position actuator ("gripper", 0 … 0.04 m per finger) on ``finger_joint1``, with
``finger_joint2`` coupled to it by a joint equality. Arm actuators are position servos ("actuator1" …
"actuator7"), critically damped, their force limited to the joint's torque limit.

Each link frame follows Craig's convention: T = RotX(α) · TransX(a) · RotZ(θ) · TransZ(d), so a body sits at
``(a, −d sin α, d cos α)`` in its parent, turned by RotX(α), with its hinge along its own z.

    spec = build_panda_spec()
    model = spec.compile()
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

__all__ = ["PANDA_DH", "PANDA_HOME", "PANDA_LIMITS", "PANDA_TCP_M", "build_panda_spec", "panda_xml"]

# (a, d, alpha) per joint 1..7 and the flange [m, m, rad] (Franka's published modified-DH table).
PANDA_DH = ((0.0, 0.333, 0.0), (0.0, 0.0, -math.pi / 2), (0.0, 0.316, math.pi / 2), (0.0825, 0.0, math.pi / 2),
            (-0.0825, 0.384, -math.pi / 2), (0.0, 0.0, math.pi / 2), (0.088, 0.0, math.pi / 2))
PANDA_FLANGE_D = 0.107
PANDA_TCP_M = 0.1034  # fingertip centre beyond the flange
PANDA_HOME = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)  # the usual ready pose [rad]
# (lower, upper) [rad], velocity [rad/s], torque [N m] per joint.
PANDA_LIMITS = (((-2.8973, 2.8973), 2.1750, 87.0), ((-1.7628, 1.7628), 2.1750, 87.0),
                ((-2.8973, 2.8973), 2.1750, 87.0), ((-3.0718, -0.0698), 2.1750, 87.0),
                ((-2.8973, 2.8973), 2.6100, 12.0), ((-0.0175, 3.7525), 2.6100, 12.0),
                ((-2.8973, 2.8973), 2.6100, 12.0))
_LINK_MASS_KG = (4.97, 0.65, 3.23, 3.59, 1.23, 1.67, 0.74)  # approximate published link masses
_HAND_MASS_KG, _FINGER_MASS_KG = 0.73, 0.015
_KP = (2000.0, 2000.0, 2000.0, 2000.0, 500.0, 500.0, 500.0)  # position servo gains [N m / rad]
_FINGER_KP, _FINGER_FORCE_N = 3000.0, 70.0  # about 60 N on a 5 cm object; 70 N: the continuous grasp force
_FINGER_BASE_M = 0.0584  # finger joint origins below the hand frame


def _dh_frame(a: float, d: float, alpha: float) -> tuple[list[float], list[float]]:
    """(pos, quat w x y z) of a link frame in its parent for θ = 0."""
    pos = [a, -d * math.sin(alpha), d * math.cos(alpha)]
    quat = [math.cos(alpha / 2), math.sin(alpha / 2), 0.0, 0.0]
    return pos, quat


def _capsule(body, name: str, start, end, radius: float, mass: float) -> None:
    body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[*start, *end], size=[radius, 0, 0],
                  mass=mass, group=1, contype=1, conaffinity=3, rgba=[0.92, 0.92, 0.92, 1.0])


def build_panda_spec(name_prefix: str = "") -> mujoco.MjSpec:
    """The Panda on its base at the origin (z up), as an editable spec; ``name_prefix`` goes before every name."""
    spec = mujoco.MjSpec()
    spec.modelname = "panda"
    spec.compiler.autolimits = True
    spec.compiler.degree = False  # ranges in radians, as published
    spec.option.timestep = 0.002
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    p = name_prefix
    parent = spec.worldbody.add_body(name=f"{p}link0")
    _capsule(parent, f"{p}link0_c", [0, 0, 0.05], [0, 0, 0.14], 0.07, 3.06)
    next_dh = list(PANDA_DH[1:]) + [(0.0, PANDA_FLANGE_D, 0.0)]
    for i, ((a, d, alpha), ((lo, hi), _, torque)) in enumerate(zip(PANDA_DH, PANDA_LIMITS), start=1):
        pos, quat = _dh_frame(a, d, alpha)
        body = parent.add_body(name=f"{p}link{i}", pos=pos, quat=quat, gravcomp=1)
        body.add_joint(name=f"{p}joint{i}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1], range=[lo, hi],
                       armature=0.1, damping=1.0)
        # The link's capsule runs from its joint towards the next joint's origin (in this link's frame).
        na, nd, nalpha = next_dh[i - 1]
        child, _ = _dh_frame(na, nd, nalpha)
        end = np.array(child) if np.linalg.norm(child) > 0.02 else np.array([0.0, 0.0, -0.08])
        _capsule(body, f"{p}link{i}_c", [0, 0, 0], end.tolist(), 0.06 if i <= 4 else 0.05, _LINK_MASS_KG[i - 1])
        spec.add_actuator(name=f"{p}actuator{i}", target=f"{p}joint{i}", trntype=mujoco.mjtTrn.mjTRN_JOINT,
                          ctrlrange=[lo, hi], forcerange=[-torque, torque], forcelimited=1,
                          biastype=mujoco.mjtBias.mjBIAS_AFFINE,
                          gainprm=[_KP[i - 1]] + [0] * 9, biasprm=[0, -_KP[i - 1], -2 * math.sqrt(_KP[i - 1])] + [0] * 7)
        parent = body
    _add_hand(spec, parent, p)
    _exclude_neighbours(spec, p)
    spec.add_key(name=f"{p}home", qpos=list(PANDA_HOME) + [0.04, 0.04], ctrl=list(PANDA_HOME) + [0.04])
    return spec


def _exclude_neighbours(spec: mujoco.MjSpec, p: str) -> None:
    """No contacts between bodies up to three apart along the chain: their capsules overlap at the joints by
    design (MuJoCo already skips parent and child); farther pairs, such as the hand and the base, still collide."""
    chain = [f"{p}link{i}" for i in range(8)] + [f"{p}hand"]
    pairs = [(a, b) for i, a in enumerate(chain) for b in chain[i + 2: i + 4]]
    pairs += [(f"{p}link{i}", f"{p}{side}_finger") for i in (5, 6, 7) for side in ("left", "right")]
    pairs += [(f"{p}left_finger", f"{p}right_finger")]
    for a, b in pairs:
        spec.add_exclude(bodyname1=a, bodyname2=b)


def _add_hand(spec: mujoco.MjSpec, link7, p: str) -> None:
    turn = -math.pi / 4
    hand = link7.add_body(name=f"{p}hand", pos=[0, 0, PANDA_FLANGE_D], quat=[math.cos(turn / 2), 0, 0,
                                                                                math.sin(turn / 2)], gravcomp=1)
    hand.add_geom(name=f"{p}hand_c", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[0, 0, 0.03], size=[0.03, 0.1, 0.03],
                  mass=_HAND_MASS_KG, group=1, contype=1, conaffinity=3, rgba=[0.92, 0.92, 0.92, 1.0])
    hand.add_site(name=f"{p}tcp", pos=[0, 0, PANDA_TCP_M], size=[0.01, 0, 0], group=1)
    # The grasp point: the middle of the finger pads (the tasks' "ee"), 2.5 cm short of the fingertips.
    hand.add_site(name=f"{p}grasp", pos=[0, 0, _FINGER_BASE_M + 0.03], size=[0.01, 0, 0], group=1)
    for side, sign, joint in (("left", 1.0, "finger_joint1"), ("right", -1.0, "finger_joint2")):
        finger = hand.add_body(name=f"{p}{side}_finger", pos=[0, 0, _FINGER_BASE_M], gravcomp=1)
        finger.add_joint(name=f"{p}{joint}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, sign, 0], range=[0, 0.04],
                         armature=0.01, damping=300.0)
        finger.add_geom(name=f"{p}{side}_finger_pad", type=mujoco.mjtGeom.mjGEOM_BOX,
                        pos=[0, sign * 0.012, 0.0275], size=[0.012, 0.008, 0.0275], mass=_FINGER_MASS_KG, group=1,
                        contype=1, conaffinity=3, condim=4, friction=[1.5, 0.01, 0.001], solimp=[0.95, 0.99, 0.001, 0.5, 2],
                        rgba=[0.2, 0.2, 0.2, 1])
    spec.add_equality(name=f"{p}finger_coupling", type=mujoco.mjtEq.mjEQ_JOINT, name1=f"{p}finger_joint2",
                      name2=f"{p}finger_joint1", data=[0, 1, 0, 0, 0] + [0] * 7)
    spec.add_actuator(name=f"{p}gripper", target=f"{p}finger_joint1", trntype=mujoco.mjtTrn.mjTRN_JOINT,
                      ctrlrange=[0, 0.04], forcerange=[-_FINGER_FORCE_N, _FINGER_FORCE_N], forcelimited=1,
                      biastype=mujoco.mjtBias.mjBIAS_AFFINE,
                      gainprm=[_FINGER_KP] + [0] * 9, biasprm=[0, -_FINGER_KP, 0] + [0] * 7)


def panda_xml() -> str:
    """The built-in Panda as MJCF text."""
    spec = build_panda_spec()
    spec.compile()
    return spec.to_xml()
