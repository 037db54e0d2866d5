"""Retargeting with mink IK: a hand target → arm joint targets; human keypoints → avatar joint targets.

The arm retargeter solves IK on the simulation's own model (attribute ``ik_model``), so its collision
limit sees the human, the object and the table where the simulation has them; its QP moves the arm's
joints only (mink builds it on the whole model, the held degrees of freedom are dropped before the solver:
a replayed human adds about 100). The avatar retargeter solves on a kinematic copy of the avatar (its body
subtree copied out of the model: bodies, joints, sites, no geoms), which needs no collision geometry. Each
owns a :class:`mink.Configuration`, runs a few differential-IK iterations per call (the "daqp" QP solver,
tasks ``FrameTask`` + ``PostureTask``, limits ``ConfigurationLimit``, for the arm also ``VelocityLimit``
and ``CollisionAvoidanceLimit`` when given) and warm-starts each call from the previous solution. One iteration is a full Gauss-Newton step: the QP's displacement is integrated whole
(velocity × :data:`IK_DT`). Outputs are joint targets for position actuators (``ctrl = q / gear``); the
simulation's ``data`` is only read (initial configuration, other actuators' ctrl).

Avatar scaling (:func:`scale_keypoints`): the human and the avatar differ in size and proportions, so the
human keypoints are rebuilt on the avatar's segment lengths before they become IK targets. Walking the
keypoint tree of the :class:`AvatarMap` from its root, every bone keeps the human's direction and takes the
avatar's length: ``target[child] = target[parent] + L_avatar * (x[child] - x[parent]) / L_human``.
Each keypoint's offset from its chain root (hip, shoulder, ...) is therefore the sum of its chain's bones,
each scaled by avatar_length / human_length. With one ratio per limb chain this is the classic "scale the
offset from the chain root" rule; per bone it stays exact when the avatar's thigh/shin or upper-arm/forearm
proportions differ from the human's (a single chain ratio would then put the knee or elbow where the
avatar cannot reach). The root (pelvis) target is the human root with its height above the ground scaled by
the leg-length ratio (horizontal position kept, plus ``offset_world``), so the scaled feet meet the ground.
The pelvis orientation follows the human pelvis when the map names its axes (left hip, right hip, spine).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import mink
import mujoco
import numpy as np
import numpy.typing as npt
import qpsolvers

from unimask.skeleton import Skeleton

__all__ = [
    "H36M_AVATAR_MAP",
    "IK_DT",
    "IK_SOLVER",
    "ArmCommand",
    "ArmRetargeter",
    "AvatarCommand",
    "AvatarMap",
    "AvatarRetargeter",
    "avatar_segment_lengths",
    "keypoint_error",
    "scale_keypoints",
]

IK_SOLVER = "daqp"
IK_DT = 1.0  # [s]; only scales the IK velocity, which is integrated over it: one full step per iteration
_MIN_BONE_M = 1e-6  # shorter human bones keep their (unscaled) offset [m]
_GRIPPER_WORDS = {"open": 1.0, "closed": 0.0, "close": 0.0}
_ACTUATED_JOINT_TYPES = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))


# --- Name lookups and input checks -----------------------------------------------------------------


def _name_id(model: mujoco.MjModel, obj: mujoco.mjtObj, kind: str, count: int, name: str) -> int:
    """Id of a named model object; the error lists the valid names of that kind."""
    idx = mujoco.mj_name2id(model, obj, name)
    if idx < 0:
        names = [mujoco.mj_id2name(model, obj, i) for i in range(count)]
        valid = ", ".join(n for n in names if n) or "(none)"
        raise ValueError(f"model has no {kind} {name!r}; {kind}s: {valid}")
    return idx


def _site_id(model: mujoco.MjModel, name: str) -> int:
    return _name_id(model, mujoco.mjtObj.mjOBJ_SITE, "site", model.nsite, name)


def _body_id(model: mujoco.MjModel, name: str) -> int:
    return _name_id(model, mujoco.mjtObj.mjOBJ_BODY, "body", model.nbody, name)


def _point(value: npt.ArrayLike, what: str) -> np.ndarray:
    """A finite (3,) point [m]; ValueError naming ``what`` otherwise."""
    point = np.asarray(value, dtype=np.float64)
    if point.shape != (3,):
        raise ValueError(f"{what} must have shape (3,), got {point.shape}")
    if not np.isfinite(point).all():
        raise ValueError(f"{what} must be finite, got {point}")
    return point


def _unit_quat(value: npt.ArrayLike, what: str) -> np.ndarray:
    """A finite, normalised (w, x, y, z) quaternion; ValueError otherwise."""
    quat = np.asarray(value, dtype=np.float64)
    norm = float(np.linalg.norm(quat)) if quat.shape == (4,) else 0.0
    if quat.shape != (4,) or not np.isfinite(quat).all() or norm < 1e-9:
        raise ValueError(f"{what} must be a finite, non-zero (w, x, y, z) quaternion, got {value}")
    return quat / norm


# --- Model structure -------------------------------------------------------------------------------


def _chain_joints(model: mujoco.MjModel, body_id: int) -> list[int]:
    """Joints on the path from the world to ``body_id``, root first."""
    joints: list[int] = []
    while body_id > 0:
        start, num = model.body_jntadr[body_id], model.body_jntnum[body_id]
        joints[:0] = range(start, start + num) if num > 0 else []
        body_id = model.body_parentid[body_id]
    return joints


def _actuated_joints(model: mujoco.MjModel) -> dict[int, int]:
    """Joint id → the actuator that drives it directly (trntype joint)."""
    return {int(model.actuator_trnid[a, 0]): a for a in range(model.nu)
            if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT}


def _joint_actuators(model: mujoco.MjModel, joint_ids: Sequence[int]) -> list[int]:
    """For each joint, the actuator that drives it directly (trntype joint); ValueError if one has none."""
    by_joint = _actuated_joints(model)
    missing = [model.joint(j).name for j in joint_ids if j not in by_joint]
    if missing:
        raise ValueError(f"joints without a joint actuator: {', '.join(missing)}")
    return [by_joint[j] for j in joint_ids]


def _in_subtree(model: mujoco.MjModel, body: int, root: int) -> bool:
    """Whether ``body`` is ``root`` or one of its descendants."""
    while body > 0 and body != root:
        body = int(model.body_parentid[body])
    return body == root


def _kinematics_at(model: mujoco.MjModel, qpos: np.ndarray) -> mujoco.MjData:
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    return data


_QPOS_WIDTH = {int(mujoco.mjtJoint.mjJNT_FREE): 7, int(mujoco.mjtJoint.mjJNT_BALL): 4,
               int(mujoco.mjtJoint.mjJNT_SLIDE): 1, int(mujoco.mjtJoint.mjJNT_HINGE): 1}
_MIN_MASS_KG, _MIN_INERTIA = 1e-3, 1e-6  # floors that keep massless bodies of a copy compilable


class _KinematicCopy:
    """One body subtree of a model, copied as a model of its own: bodies, joints and sites, no geoms.

    The avatar's IK runs on the copy, so the QP has only the subtree's degrees of freedom however much else
    the scene holds (a replayed human adds about 100). The subtree must hang from the world or from bodies welded to
    it; its root keeps its world pose at ``qpos0``. Joints and sites keep their names.
    """

    def __init__(self, model: mujoco.MjModel, root: int) -> None:
        parent = int(model.body_parentid[root])
        if model.body_weldid[parent] != 0:
            raise ValueError(f"body {model.body(root).name!r} hangs from a moving body; IK needs a fixed mount")
        spec = mujoco.MjSpec()
        spec.compiler.degree = False
        rest = _kinematics_at(model, model.qpos0)
        copies: dict[int, mujoco.MjsBody] = {}
        for body in range(root, model.nbody):
            if _in_subtree(model, body, root):
                copies[body] = self._add_body(model, rest, body, root, copies.get(int(model.body_parentid[body])),
                                              spec.worldbody)
        spec.modelname = f"{model.body(root).name}_kinematics"
        self.model = spec.compile()
        full_idx: list[int] = []
        copy_idx: list[int] = []
        for j in range(self.model.njnt):
            width = _QPOS_WIDTH[int(self.model.jnt_type[j])]
            full = int(model.joint(self.model.joint(j).name).qposadr[0])
            full_idx.extend(range(full, full + width))
            copy_idx.extend(range(self.model.jnt_qposadr[j], self.model.jnt_qposadr[j] + width))
        self._full_idx, self._copy_idx = np.array(full_idx, dtype=int), np.array(copy_idx, dtype=int)

    @staticmethod
    def _add_body(model: mujoco.MjModel, rest: mujoco.MjData, body: int, root: int, parent: mujoco.MjsBody | None,
                  world: mujoco.MjsBody) -> mujoco.MjsBody:
        pos, quat = np.array(model.body_pos[body]), np.array(model.body_quat[body])
        if body == root:  # place the root in the world: T_world_from_parent (static) @ T_parent_from_body
            up = int(model.body_parentid[body])
            pos = rest.xpos[up] + rest.xmat[up].reshape(3, 3) @ pos
            mujoco.mju_mulQuat(quat, np.array(rest.xquat[up]), np.array(model.body_quat[body]))
        copy = (world if parent is None else parent).add_body(
            name=model.body(body).name, pos=pos, quat=quat, mass=max(float(model.body_mass[body]), _MIN_MASS_KG),
            ipos=model.body_ipos[body], iquat=model.body_iquat[body],
            inertia=np.maximum(model.body_inertia[body], _MIN_INERTIA), explicitinertial=True)
        for j in range(model.body_jntadr[body], model.body_jntadr[body] + model.body_jntnum[body]):
            _copy_joint(model, j, copy)
        for s in range(model.nsite):
            if model.site_bodyid[s] == body:
                copy.add_site(name=model.site(s).name, pos=model.site_pos[s], quat=model.site_quat[s])
        return copy

    def to_copy(self, qpos_full: np.ndarray) -> np.ndarray:
        """(nq_copy,) configuration of the copy taken from a full-model configuration."""
        qpos = np.array(self.model.qpos0)
        qpos[self._copy_idx] = np.asarray(qpos_full)[self._full_idx]
        return qpos

    def to_full(self, qpos_copy: np.ndarray, qpos_full: np.ndarray) -> np.ndarray:
        """A copy of ``qpos_full`` with the subtree's coordinates replaced by ``qpos_copy``."""
        qpos = np.array(qpos_full, dtype=np.float64)
        qpos[self._full_idx] = np.asarray(qpos_copy)[self._copy_idx]
        return qpos


def _copy_joint(model: mujoco.MjModel, j: int, body: mujoco.MjsBody) -> None:
    kind = int(model.jnt_type[j])
    name = model.joint(j).name
    if kind == int(mujoco.mjtJoint.mjJNT_FREE):
        body.add_freejoint(name=name)
        return
    limited = mujoco.mjtLimited.mjLIMITED_TRUE if model.jnt_limited[j] else mujoco.mjtLimited.mjLIMITED_FALSE
    ref = float(model.qpos0[model.jnt_qposadr[j]]) if kind in _ACTUATED_JOINT_TYPES else 0.0
    body.add_joint(name=name, type=mujoco.mjtJoint(kind), axis=model.jnt_axis[j], pos=model.jnt_pos[j],
                   range=model.jnt_range[j], limited=limited, ref=ref)


def _ctrl_for(model: mujoco.MjModel, base_ctrl: np.ndarray, actuators: Sequence[int], q: np.ndarray) -> np.ndarray:
    """``base_ctrl`` with the position targets ``q`` written to ``actuators`` (ctrl = q / gear, clipped)."""
    ctrl = np.array(base_ctrl, dtype=np.float64)
    act = np.asarray(actuators, dtype=int)
    if act.size:
        ctrl[act] = q / model.actuator_gear[act, 0]
        limited = model.actuator_ctrllimited[act].astype(bool)
        lo, hi = model.actuator_ctrlrange[act].T
        ctrl[act] = np.where(limited, np.clip(ctrl[act], lo, hi), ctrl[act])
    return ctrl


def _iterate(
    configuration: mink.Configuration,
    tasks: Sequence[mink.Task],
    limits: Sequence[mink.Limit],
    iterations: int,
    damping: float,
    done: Callable[[], bool],
    step_tolerance: float,
    dofs: np.ndarray | None = None,
) -> int:
    """Run up to ``iterations`` IK steps; stop early when ``done()`` or the step is below ``step_tolerance``.

    Args:
        dofs: the degrees of freedom IK may move (None: all); the others keep zero velocity.

    Returns:
        The number of steps taken.
    """
    for i in range(iterations):
        if done():
            return i
        if dofs is None:
            velocity = mink.solve_ik(configuration, tasks, IK_DT, IK_SOLVER, damping=damping, limits=limits)
        else:
            velocity = _solve_on_dofs(configuration, tasks, limits, damping, dofs)
        configuration.integrate_inplace(velocity, IK_DT)
        if float(np.max(np.abs(velocity))) * IK_DT < step_tolerance:
            return i + 1
    return iterations


def _solve_on_dofs(configuration: mink.Configuration, tasks: Sequence[mink.Task], limits: Sequence[mink.Limit],
                   damping: float, dofs: np.ndarray) -> np.ndarray:
    """mink's IK step with every degree of freedom but ``dofs`` held still: mink builds the QP on the whole
    model, and only the free variables go to the solver (the frozen ones are zero, so their columns and the
    rows that only they enter drop out). The same solution as ``mink.solve_ik`` with a ``DofFreezingTask``
    on the rest, about 20x cheaper to solve when the scene holds a replayed human (about 100 frozen dofs)."""
    problem = mink.build_ik(configuration, tasks, IK_DT, damping, limits)
    reduced = qpsolvers.Problem(problem.P[np.ix_(dofs, dofs)], problem.q[dofs])
    if problem.G is not None:
        G = problem.G[:, dofs]
        keep = np.any(G != 0.0, axis=1) & np.isfinite(problem.h)
        reduced.G, reduced.h = G[keep], problem.h[keep]
    result = qpsolvers.solve_problem(reduced, solver=IK_SOLVER)
    if not result.found:
        raise mink.NoSolutionFound(IK_SOLVER)
    velocity = np.zeros(configuration.model.nv)
    velocity[dofs] = result.x / IK_DT
    return velocity


# --- Arm -------------------------------------------------------------------------------------------


class ArmCommand(NamedTuple):
    """One arm retargeting result.

    Attributes:
        joint_targets: (n_arm,) arm joint targets [rad], in :attr:`ArmRetargeter.arm_joints` order.
        gripper_targets: (n_grip,) finger joint targets [m], in :attr:`ArmRetargeter.gripper_joints` order.
        ctrl: (nu,) a full ctrl vector: the data's ctrl with arm and gripper actuators set.
        target_pos_world: (3,) the end-effector target actually used, after the reach clamp [m].
        clamped: True when the requested target lay beyond the reach and was projected onto it.
        position_error: distance from the end effector to ``target_pos_world`` at the IK solution [m].
        iterations: IK iterations run in this call.
        collision_engaged: a collision-avoidance pair was within the detection distance at the solution (its
            row was in the QP).
    """

    joint_targets: np.ndarray
    gripper_targets: np.ndarray
    ctrl: np.ndarray
    target_pos_world: np.ndarray
    clamped: bool
    position_error: float
    iterations: int
    collision_engaged: bool = False


class ArmRetargeter:
    """End-effector targets in the world → arm joint targets, by mink IK on the ``ee_site`` frame.

    The arm joints are those on the kinematic path from the world to ``ee_site``; the gripper joints are the
    slide joints below the end effector's body (their targets come from the open/close command, not IK).
    Reach clamp: a target farther than ``reach_margin * reach`` from the reach centre (the anchor of the arm's
    second joint, the shoulder) is moved onto that sphere, on the line to the centre. ``reach`` defaults to
    the sum of the distances between successive joint anchors and the site, the arm's length fully
    stretched.

    Attributes:
        ik_model: the model IK runs on: the simulation's own.
        configuration: the mink configuration on ``ik_model``: the current IK solution.
        arm_joints: names of the IK-driven joints, root first.
        gripper_joints: names of the finger joints.
        arm_dofs: the arm joints' degrees of freedom in the model (the only ones IK moves).
        reach: stretched length from the shoulder to the end effector [m].

    Example::

        ik = ArmRetargeter(model, data)
        command = ik.solve(hand_pos_world, gripper="open")
        data.ctrl[:] = command.ctrl
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        ee_site: str = "ee",
        *,
        reach: float | None = None,
        reach_margin: float = 0.97,
        iterations: int = 8,
        position_tolerance: float = 2e-4,
        orientation_tolerance: float = 2e-3,
        position_cost: float = 1.0,
        orientation_cost: float = 0.5,
        posture_cost: float = 1e-2,
        damping: float = 1e-3,
        posture_qpos: npt.ArrayLike | None = None,
        velocity_limits: Sequence[float] | None = None,
        control_dt: float | None = None,
        gripper_actuator: tuple[str, float, float] | None = None,
        avoid: Sequence[tuple[Sequence[int], Sequence[int], float]] = (),
        detection_distance_m: float = 0.15,
    ) -> None:
        """Set up the IK problem.

        Args:
            model: the simulation's model (the arm alone or inside a scene).
            data: the simulation's data; its qpos is the first warm start and (by default) the posture.
            ee_site: the end-effector site.
            reach: workspace radius around the shoulder [m]; None measures it from the model.
            reach_margin: fraction of ``reach`` that targets are clamped to (keeps the arm off full stretch).
            iterations: IK iterations per :meth:`solve` call (fewer when converged).
            position_tolerance: end-effector distance at which a call stops iterating [m].
            orientation_tolerance: orientation error at which a call stops iterating, when targeted [rad].
            position_cost: FrameTask position cost [1/m].
            orientation_cost: FrameTask orientation cost [1/rad], used when a target orientation is given.
            posture_cost: PostureTask cost [1/rad] (a weak pull towards ``posture_qpos``).
            damping: Levenberg-Marquardt damping of the IK QP.
            posture_qpos: (nq,) posture target; None uses ``data.qpos`` at construction.
            velocity_limits: the arm joints' velocity limits [rad/s], root first (None: unlimited). With
                ``control_dt``, mink's ``VelocityLimit`` caps each of a call's ``iterations`` steps at
                limit · control_dt / iterations, so that one call, one control period, moves no joint target
                faster than its limit.
            control_dt: the control period the limits refer to [s] (needed with ``velocity_limits``).
            gripper_actuator: (name, open ctrl, closed ctrl) of one actuator that drives every finger (a
                tendon actuator, as in Menagerie's Panda); None: each finger joint's own position actuator.
            avoid: (robot geom ids, other geom ids, minimum distance [m]) groups for mink's
                ``CollisionAvoidanceLimit``: no IK step brings a pair closer than the distance (pairs in
                contact may not come closer). The other geoms are seen where the simulation has them now.
            detection_distance_m: pairs farther apart than this are left out of the QP [m].

        Raises:
            ValueError: an unknown site (listing the valid ones), an arm without two joints, a bad setting.
        """
        if not 0.0 < reach_margin <= 1.0:
            raise ValueError(f"reach_margin must be in (0, 1], got {reach_margin}")
        if iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {iterations}")
        self.model, self.data = model, data
        self.ee_site = ee_site
        self.ik_model = ik = model
        self._site = _site_id(model, ee_site)
        chain = _chain_joints(ik, int(ik.site_bodyid[self._site]))
        if len(chain) < 2:
            raise ValueError(f"site {ee_site!r} has {len(chain)} joints between it and the world; an arm needs 2+")
        self._arm = chain
        grip = self._gripper_joint_ids()
        self.arm_joints = tuple(ik.joint(j).name for j in chain)
        self.gripper_joints = tuple(ik.joint(j).name for j in grip)
        self._arm_qadr = ik.jnt_qposadr[chain]
        self._arm_act = _joint_actuators(model, [model.joint(n).id for n in self.arm_joints])
        # A coupled gripper (one actuator, the other finger following through an equality) drives only the
        # finger joints that have an actuator of their own.
        grip_ids = [model.joint(n).id for n in self.gripper_joints]
        actuated = _actuated_joints(model)
        driven = [] if gripper_actuator else [i for i, j in enumerate(grip_ids) if j in actuated]
        if grip_ids and not driven and not gripper_actuator:
            raise ValueError(f"gripper joints without a joint actuator: {', '.join(self.gripper_joints)}; "
                             f"name the actuator that drives them (gripper_actuator)")
        self._gripper_actuator = None
        if gripper_actuator:
            name, open_ctrl, closed_ctrl = gripper_actuator
            self._gripper_actuator = (_name_id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, "actuator", model.nu, name),
                                      float(open_ctrl), float(closed_ctrl))
        self._grip_driven = np.array(driven, dtype=int)
        self._grip_act = _joint_actuators(model, [grip_ids[i] for i in driven])
        self._grip_range = ik.jnt_range[grip].copy()
        self.iterations, self.position_tolerance, self.damping = iterations, position_tolerance, damping
        self.orientation_tolerance = orientation_tolerance
        self._orientation_active = False
        self.orientation_cost = orientation_cost
        arm_dofs = ik.jnt_dofadr[chain]
        limited = [j for j in range(ik.njnt) if ik.jnt_limited[j] and int(ik.jnt_type[j]) in _ACTUATED_JOINT_TYPES]
        self._limited_qadr, self._limited_range = ik.jnt_qposadr[limited], ik.jnt_range[limited]
        self.configuration = mink.Configuration(ik, self._ik_qpos(data.qpos, data.qpos))
        self._ee_task = mink.FrameTask(ee_site, "site", position_cost=position_cost, orientation_cost=0.0,
                                       lm_damping=0.1)
        posture_costs = np.zeros(ik.nv)
        posture_costs[arm_dofs] = posture_cost
        self._posture = mink.PostureTask(ik, cost=posture_costs)
        self._posture.set_target(np.array(data.qpos if posture_qpos is None else posture_qpos, dtype=np.float64))
        # IK moves the arm only: the human, the object and the fingers stay where the simulation has them.
        self.arm_dofs = np.asarray(arm_dofs, dtype=int)
        self._limits = [mink.ConfigurationLimit(ik)]
        if velocity_limits is not None:
            if control_dt is None or len(velocity_limits) != len(self.arm_joints):
                raise ValueError(f"velocity_limits needs control_dt and one limit per arm joint "
                                 f"({len(self.arm_joints)}: {', '.join(self.arm_joints)})")
            per_step = {name: float(v) * control_dt / (iterations * IK_DT)
                        for name, v in zip(self.arm_joints, velocity_limits)}
            self._limits.append(mink.VelocityLimit(ik, per_step))
        self.collision_limits = [
            mink.CollisionAvoidanceLimit(ik, [(list(robot), list(other))], minimum_distance_from_collisions=distance,
                                         collision_detection_distance=detection_distance_m)
            for robot, other, distance in avoid if len(robot) and len(other)]
        self._limits += self.collision_limits
        self.reach = self._measure_reach() if reach is None else float(reach)
        self.reach_margin = reach_margin

    # -- structure --

    def _gripper_joint_ids(self) -> list[int]:
        """Slide joints in the subtree of the end effector's body."""
        ik = self.ik_model
        ee_body = int(ik.site_bodyid[self._site])
        return [j for j in range(ik.njnt) if _in_subtree(ik, int(ik.jnt_bodyid[j]), ee_body)
                and int(ik.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_SLIDE)]

    def _measure_reach(self) -> float:
        """Sum of distances between successive joint anchors (from the shoulder) and the site [m]."""
        data = _kinematics_at(self.ik_model, self.configuration.q)
        points = [data.xanchor[j] for j in self._arm[1:]] + [data.site_xpos[self._site]]
        return float(sum(np.linalg.norm(b - a) for a, b in zip(points[:-1], points[1:])))

    def reach_center_world(self) -> np.ndarray:
        """(3,) centre of the reach sphere: the shoulder joint's anchor at the current solution [m]."""
        return np.array(self.configuration.data.xanchor[self._arm[1]])

    # -- solving --

    def reset(self, qpos: npt.ArrayLike | None = None) -> None:
        """Restart the warm start from ``qpos`` (nq,), or from the simulation's current ``data.qpos``."""
        qpos = self.data.qpos if qpos is None else qpos
        self.configuration.update(self._ik_qpos(qpos, qpos))

    def _ik_qpos(self, arm_qpos: npt.ArrayLike, world_qpos: npt.ArrayLike) -> np.ndarray:
        """The IK configuration: the arm from ``arm_qpos`` (the warm start), everything else from ``world_qpos``
        (the simulation now), limited hinge and slide joints inside their ranges (a finger pressed a hair past
        its stop would make the frozen QP infeasible)."""
        q = np.array(world_qpos, dtype=np.float64)
        q[self._arm_qadr] = np.asarray(arm_qpos)[self._arm_qadr]
        q[self._limited_qadr] = np.clip(q[self._limited_qadr], *self._limited_range.T)
        return q

    def clamp(self, target_pos_world: npt.ArrayLike) -> tuple[np.ndarray, bool]:
        """Project a target onto the reach sphere if it lies outside; returns (target [m], clamped)."""
        target = _point(target_pos_world, "target_pos_world")
        center = self.reach_center_world()
        radius = self.reach_margin * self.reach
        offset = target - center
        distance = float(np.linalg.norm(offset))
        if distance <= radius:
            return target, False
        return center + offset * (radius / distance), True

    def solve(
        self,
        target_pos_world: npt.ArrayLike,
        target_quat_world: npt.ArrayLike | None = None,
        *,
        gripper: str | float = "open",
        iterations: int | None = None,
    ) -> ArmCommand:
        """Joint targets that bring the end effector to a world target.

        Args:
            target_pos_world: (3,) end-effector position target [m].
            target_quat_world: optional (4,) end-effector orientation target (w, x, y, z); None leaves the
                orientation free.
            gripper: "open", "closed" or an opening fraction in [0, 1].
            iterations: IK iterations for this call (default: the constructor's).

        Returns:
            The command; ``clamped`` says whether the target was moved onto the reach sphere.

        Raises:
            ValueError: a non-finite or malformed target, a bad gripper command.
        """
        self.configuration.update(self._ik_qpos(self.configuration.q, self.data.qpos))
        target, clamped = self.clamp(target_pos_world)
        gripper_targets = self.gripper_targets(gripper)
        if target_quat_world is None:
            rotation = mink.SO3.identity()
            self._ee_task.set_orientation_cost(0.0)
        else:
            rotation = mink.SO3(wxyz=_unit_quat(target_quat_world, "target_quat_world"))
            self._ee_task.set_orientation_cost(self.orientation_cost)
        self._ee_task.set_target(mink.SE3.from_rotation_and_translation(rotation, target))
        self._orientation_active = target_quat_world is not None
        steps = _iterate(self.configuration, [self._ee_task, self._posture], self._limits,
                         self.iterations if iterations is None else iterations, self.damping, self._converged, 1e-7,
                         self.arm_dofs)
        joint_targets = self.configuration.q[self._arm_qadr]
        ctrl = self.with_gripper(_ctrl_for(self.model, self.data.ctrl, self._arm_act, joint_targets), gripper)
        return ArmCommand(joint_targets, gripper_targets, ctrl, target, clamped, self._position_error(), steps,
                          self._collision_engaged())

    def _collision_engaged(self) -> bool:
        return any(np.isfinite(limit.compute_qp_inequalities(self.configuration, IK_DT).h).any()
                   for limit in self.collision_limits)

    def with_gripper(self, ctrl: np.ndarray, gripper: str | float) -> np.ndarray:
        """A copy of the ctrl vector with the gripper's actuators set for "open", "closed" or a fraction."""
        ctrl = _ctrl_for(self.model, ctrl, self._grip_act, self.gripper_targets(gripper)[self._grip_driven])
        if self._gripper_actuator is not None:
            actuator, open_ctrl, closed_ctrl = self._gripper_actuator
            ctrl[actuator] = closed_ctrl + self._gripper_fraction(gripper) * (open_ctrl - closed_ctrl)
        return ctrl

    def gripper_targets(self, gripper: str | float) -> np.ndarray:
        """(n_grip,) finger joint targets [m] for "open", "closed" or an opening fraction in [0, 1]."""
        lo, hi = self._grip_range.T
        return lo + self._gripper_fraction(gripper) * (hi - lo)

    @staticmethod
    def _gripper_fraction(gripper: str | float) -> float:
        if isinstance(gripper, str):
            if gripper not in _GRIPPER_WORDS:
                raise ValueError(f"unknown gripper command {gripper!r}; expected one of "
                                 f"{', '.join(_GRIPPER_WORDS)} or a fraction in [0, 1]")
            return _GRIPPER_WORDS[gripper]
        fraction = float(gripper)
        if not 0.0 <= fraction <= 1.0:
            raise ValueError(f"gripper opening fraction must be in [0, 1], got {gripper}")
        return fraction

    def _position_error(self) -> float:
        target = self._ee_task.transform_target_to_world.translation()
        return float(np.linalg.norm(self.configuration.data.site_xpos[self._site] - target))

    def _converged(self) -> bool:
        """Position within ``position_tolerance`` and, if targeted, orientation within ``orientation_tolerance``."""
        error = self._ee_task.compute_error(self.configuration)  # (6,): position [m], rotation [rad]
        rotation_ok = not self._orientation_active or np.linalg.norm(error[3:]) < self.orientation_tolerance
        return bool(np.linalg.norm(error[:3]) < self.position_tolerance and rotation_ok)


# --- Avatar ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AvatarMap:
    """How the keypoints of a human skeleton drive the avatar.

    Attributes:
        root: the human joint placed at the avatar's pelvis site (root of ``bones``).
        sites: (human joint, avatar site) pairs: where each keypoint lands on the avatar.
        bones: (parent, child) human joints, parents first, forming a tree rooted at ``root``; each is scaled
            to the length between the two joints' avatar sites.
        leg_bones: bones whose summed length ratio scales the root's height above the ground.
        pelvis_axes: (left hip, right hip, spine) joints that give the pelvis orientation, or None.
        costs: (avatar site, position cost [1/m]) pairs of the IK FrameTasks; sites not listed get none.
        error_sites: avatar sites averaged by the keypoint error.
    """

    root: str
    sites: tuple[tuple[str, str], ...]
    bones: tuple[tuple[str, str], ...]
    leg_bones: tuple[tuple[str, str], ...]
    pelvis_axes: tuple[str, str, str] | None
    costs: tuple[tuple[str, float], ...]
    error_sites: tuple[str, ...]

    def __post_init__(self) -> None:
        site_of = dict(self.sites)
        seen = {self.root}
        for parent, child in self.bones:
            if parent not in seen:
                raise ValueError(f"avatar map: bone ({parent!r}, {child!r}) comes before its parent joint is placed")
            seen.add(child)
        unmapped = sorted(seen - set(site_of))
        if unmapped:
            raise ValueError(f"avatar map: joints without an avatar site: {', '.join(unmapped)}")
        bad_legs = [b for b in self.leg_bones if b not in self.bones]
        if bad_legs:
            raise ValueError(f"avatar map: leg bones {bad_legs} are not among the bones")
        placed = {site_of[j] for j in seen}
        stray = sorted({s for s, _ in self.costs} - placed | set(self.error_sites) - placed)
        if stray:
            raise ValueError(f"avatar map: costs or error_sites name sites no keypoint lands on: {', '.join(stray)} "
                             f"(placed: {', '.join(sorted(placed))})")

    @property
    def site_of(self) -> dict[str, str]:
        """Human joint → avatar site."""
        return dict(self.sites)

    @property
    def joints(self) -> tuple[str, ...]:
        """Human joints the map needs: the root, every bone end and the pelvis axes."""
        names = [self.root] + [c for _, c in self.bones] + list(self.pelvis_axes or ())
        return tuple(dict.fromkeys(names))


def _sided(pairs: Sequence[tuple[str, str]]) -> tuple[tuple[str, str], ...]:
    """Expand ``{Side}`` / ``{side}`` templates to Left/left and Right/right."""
    return tuple(
        (a.format(Side=cap, side=low), b.format(Side=cap, side=low))
        for cap, low in (("Left", "left"), ("Right", "right"))
        for a, b in pairs
    )


H36M_AVATAR_MAP = AvatarMap(
    root="Hips",
    sites=(("Hips", "pelvis"), ("Spine1", "chest"), ("Neck", "neck"), ("Head", "head"))
    + _sided([("{Side}Arm", "{side}_shoulder"), ("{Side}ForeArm", "{side}_elbow"), ("{Side}Hand", "{side}_hand"),
              ("{Side}UpLeg", "{side}_hip"), ("{Side}Leg", "{side}_knee"), ("{Side}Foot", "{side}_foot")]),
    bones=(("Hips", "Spine1"), ("Spine1", "Neck"), ("Neck", "Head"))
    + _sided([("Spine1", "{Side}Arm"), ("{Side}Arm", "{Side}ForeArm"), ("{Side}ForeArm", "{Side}Hand")])
    + _sided([("Hips", "{Side}UpLeg"), ("{Side}UpLeg", "{Side}Leg"), ("{Side}Leg", "{Side}Foot")]),
    leg_bones=_sided([("{Side}UpLeg", "{Side}Leg"), ("{Side}Leg", "{Side}Foot")]),
    pelvis_axes=("LeftUpLeg", "RightUpLeg", "Spine1"),
    costs=(("pelvis", 1.0), ("head", 1.0), ("chest", 0.3), ("neck", 0.3))
    + tuple((f"{s}_{p}", c) for s in ("left", "right")
            for p, c in (("hand", 1.0), ("foot", 1.0), ("elbow", 0.5), ("knee", 0.5), ("shoulder", 0.3))),
    error_sites=("pelvis", "head") + tuple(f"{s}_{p}" for s in ("left", "right")
                                           for p in ("hand", "elbow", "knee", "foot")),
)
"""Human3.6M keypoints on ``assets/avatar.xml``. It needs Hips, LeftUpLeg and RightUpLeg, which are not among the
22 predicted joints of ``h36m_skeleton(22)``: give all 32 joints' positions (as ``Clip.positions()`` does)."""


def avatar_segment_lengths(model: mujoco.MjModel, mapping: AvatarMap = H36M_AVATAR_MAP) -> dict[tuple[str, str], float]:
    """Avatar length of every bone of ``mapping``: distance between its two sites at ``qpos0`` [m].

    Raises:
        ValueError: a site of the map is not in the model (the message lists the model's sites).
    """
    data = _kinematics_at(model, model.qpos0)
    site_of = mapping.site_of
    pos = {s: data.site_xpos[_site_id(model, s)] for s in set(site_of.values())}
    return {(a, b): float(np.linalg.norm(pos[site_of[b]] - pos[site_of[a]])) for a, b in mapping.bones}


def _bone_length(keypoints: Mapping[str, np.ndarray], bone: tuple[str, str]) -> float:
    return float(np.linalg.norm(keypoints[bone[1]] - keypoints[bone[0]]))


def scale_keypoints(
    keypoints_world: Mapping[str, np.ndarray],
    avatar_lengths: Mapping[tuple[str, str], float],
    mapping: AvatarMap = H36M_AVATAR_MAP,
    *,
    ground_z: float = 0.0,
    offset_world: npt.ArrayLike = (0.0, 0.0, 0.0),
) -> dict[str, np.ndarray]:
    """Human keypoints rebuilt on the avatar's segment lengths (see the module docstring).

    Args:
        keypoints_world: human joint name → (3,) world position [m]; must hold ``mapping.joints``.
        avatar_lengths: bone → avatar length [m] (:func:`avatar_segment_lengths`).
        mapping: the keypoint tree.
        ground_z: height of the ground [m]; the root's height above it is scaled by the leg ratio.
        offset_world: (3,) translation added to every target [m] (e.g. to stand the avatar beside the human).

    Returns:
        Human joint name → (3,) scaled world target [m], for the root and every bone's child.
    """
    human_leg = sum(_bone_length(keypoints_world, b) for b in mapping.leg_bones)
    avatar_leg = sum(avatar_lengths[b] for b in mapping.leg_bones)
    leg_ratio = avatar_leg / human_leg if human_leg > _MIN_BONE_M else 1.0
    root = np.array(keypoints_world[mapping.root], dtype=np.float64)
    root[2] = ground_z + leg_ratio * (root[2] - ground_z)
    targets = {mapping.root: root + np.asarray(offset_world, dtype=np.float64)}
    for bone in mapping.bones:
        parent, child = bone
        offset = keypoints_world[child] - keypoints_world[parent]
        length = float(np.linalg.norm(offset))
        scale = avatar_lengths[bone] / length if length > _MIN_BONE_M else 1.0
        targets[child] = targets[parent] + scale * offset
    return targets


def _pelvis_rotation(keypoints_world: Mapping[str, np.ndarray], axes: tuple[str, str, str]) -> np.ndarray | None:
    """World rotation of the human pelvis (x forward, y left, z up), or None if the axes are degenerate."""
    left, right, up = (keypoints_world[n] for n in axes)
    root_to_up = up - 0.5 * (left + right)
    y = left - right
    if np.linalg.norm(y) < _MIN_BONE_M:
        return None
    y = y / np.linalg.norm(y)
    z = root_to_up - np.dot(root_to_up, y) * y
    if np.linalg.norm(z) < _MIN_BONE_M:
        return None
    z = z / np.linalg.norm(z)
    return np.column_stack([np.cross(y, z), y, z])


def keypoint_error(model: mujoco.MjModel, data: mujoco.MjData, targets_world: Mapping[str, npt.ArrayLike]) -> float:
    """Mean distance between avatar sites and their targets [m].

    Args:
        model: the model holding the sites.
        data: its data, with positions up to date (after ``mj_kinematics`` / ``mj_forward`` / ``mj_step``).
        targets_world: site name → (3,) world target [m].

    Raises:
        ValueError: an unknown site (listing the model's sites) or a non-finite target.
    """
    if not targets_world:
        raise ValueError("keypoint_error needs at least one target")
    distances = [
        np.linalg.norm(data.site_xpos[_site_id(model, site)] - _point(target, f"target of site {site!r}"))
        for site, target in targets_world.items()
    ]
    return float(np.mean(distances))


class AvatarCommand(NamedTuple):
    """One avatar retargeting result.

    Attributes:
        joint_targets: (n_act,) targets of the actuated avatar joints [rad], in
            :attr:`AvatarRetargeter.actuated_joints` order.
        ctrl: (nu,) a full ctrl vector: the data's ctrl with the avatar's actuators set.
        qpos: (nq,) the simulation's ``data.qpos`` with the avatar's coordinates (free-joint pelvis pose
            included) set from IK.
        pelvis_pos_world: (3,) IK pelvis position [m] (e.g. for the "avatar_anchor" mocap body).
        pelvis_quat_world: (4,) IK pelvis orientation (w, x, y, z).
        targets_world: avatar site → (3,) scaled keypoint target [m].
        error: mean distance of the error sites from their targets at the IK solution [m].
        iterations: IK iterations run in this call.
    """

    joint_targets: np.ndarray
    ctrl: np.ndarray
    qpos: np.ndarray
    pelvis_pos_world: np.ndarray
    pelvis_quat_world: np.ndarray
    targets_world: dict[str, np.ndarray]
    error: float
    iterations: int


class AvatarRetargeter:
    """Human keypoints in the world → avatar joint targets, by scaling (:func:`scale_keypoints`) and mink IK.

    IK tasks: a position FrameTask per site in ``mapping.costs`` (pelvis, head, hands and feet at full cost,
    elbows and knees at half, trunk points and shoulders lower), the pelvis orientation when derivable,
    a weak PostureTask towards ``qpos0`` and the joint limits. The first call after construction or
    :meth:`reset` runs ``settle_iterations`` (the avatar starts from its rest pose); later calls run
    ``iterations``, warm-started.

    Attributes:
        ik_model: the kinematic copy of the avatar that IK runs on (same joint and site names).
        configuration: the mink configuration on ``ik_model``: the current IK solution.
        actuated_joints: names of the avatar's hinge and slide joints, in the order of ``joint_targets``.
        lengths: the avatar's bone lengths of the map [m].

    Example::

        ik = AvatarRetargeter(model, data, skeleton=clip.skeleton)
        command = ik.retarget(joint_pos_world)        # (J, 3) [m], or {"Hips": ..., ...}
        data.ctrl[:] = command.ctrl
        data.mocap_pos[0], data.mocap_quat[0] = command.pelvis_pos_world, command.pelvis_quat_world
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        *,
        mapping: AvatarMap = H36M_AVATAR_MAP,
        skeleton: Skeleton | None = None,
        root_body: str = "pelvis",
        iterations: int = 4,
        settle_iterations: int = 60,
        pelvis_orientation_cost: float = 0.3,
        posture_cost: float = 1e-2,
        damping: float = 1e-3,
        step_tolerance: float = 1e-4,
        ground_z: float = 0.0,
        offset_world: npt.ArrayLike = (0.0, 0.0, 0.0),
    ) -> None:
        """Set up the scaling and the IK problem.

        Args:
            model: the simulation's model (the avatar alone or inside a scene).
            data: the simulation's data (its ctrl fills the actuators that are not the avatar's).
            mapping: which human joints drive which avatar sites.
            skeleton: the human skeleton, for (J, 3) keypoint arrays; checked against ``mapping``.
            root_body: the avatar's root body (with the free joint); its subtree's joints are the avatar's.
            iterations: IK iterations per call once warm [-].
            settle_iterations: IK iterations of the first call after a reset [-].
            pelvis_orientation_cost: FrameTask orientation cost on the pelvis [1/rad].
            posture_cost: PostureTask cost [1/rad].
            damping: Levenberg-Marquardt damping of the IK QP.
            step_tolerance: a call stops when an IK step moves no joint more than this [rad or m].
            ground_z: ground height for the root-height scaling [m].
            offset_world: (3,) translation added to all targets [m].

        Raises:
            ValueError: unknown sites or body (listing the valid ones), a skeleton lacking needed joints.
        """
        self.model, self.data, self.mapping = model, data, mapping
        self.skeleton = skeleton
        if skeleton is not None:
            self._check_skeleton(skeleton)
        self._copy = _KinematicCopy(model, _body_id(model, root_body))
        self.ik_model = ik = self._copy.model
        self.lengths = avatar_segment_lengths(ik, mapping)  # also checks that the map's sites exist
        actuated = [j for j in range(ik.njnt) if int(ik.jnt_type[j]) in _ACTUATED_JOINT_TYPES]
        if not actuated:
            raise ValueError(f"body {root_body!r} has no hinge or slide joints below it")
        self.actuated_joints = tuple(ik.joint(j).name for j in actuated)
        self._act_qadr = ik.jnt_qposadr[actuated]
        self._act = _joint_actuators(model, [model.joint(n).id for n in self.actuated_joints])
        self._root_body = ik.body(root_body).id
        self.iterations, self.settle_iterations = iterations, settle_iterations
        self.damping, self.step_tolerance = damping, step_tolerance
        self.ground_z, self.offset_world = ground_z, np.asarray(offset_world, dtype=np.float64)
        self.pelvis_orientation_cost = pelvis_orientation_cost
        self.configuration = mink.Configuration(ik, self._copy.to_copy(data.qpos))
        self._tasks = {site: mink.FrameTask(site, "site", position_cost=cost, orientation_cost=0.0)
                       for site, cost in mapping.costs if cost > 0.0}
        self._posture = mink.PostureTask(ik, cost=posture_cost)
        self._posture.set_target(np.array(ik.qpos0))
        self._limits = [mink.ConfigurationLimit(ik)]
        rest = _kinematics_at(ik, ik.qpos0)
        self._R_rest_root = rest.site_xmat[ik.site(mapping.site_of[mapping.root]).id].reshape(3, 3).copy()
        self._warm = False

    def _check_skeleton(self, skeleton: Skeleton) -> None:
        missing = [n for n in self.mapping.joints if n not in skeleton.joint_names]
        if missing:
            raise ValueError(f"skeleton {skeleton.name!r} lacks joints the avatar map needs: {', '.join(missing)} "
                             f"(needed: {', '.join(self.mapping.joints)})")

    def reset(self, qpos: npt.ArrayLike | None = None) -> None:
        """Restart from ``qpos`` (nq,) or the simulation's ``data.qpos``; the next call settles longer."""
        self.configuration.update(self._copy.to_copy(self.data.qpos if qpos is None else qpos))
        self._warm = False

    def keypoint_dict(self, keypoints: Mapping[str, npt.ArrayLike] | npt.ArrayLike,
                      skeleton: Skeleton | None = None) -> dict[str, np.ndarray]:
        """Keypoints as {joint name: (3,) world position [m]}, checked for the joints the map needs.

        Args:
            keypoints: a mapping name → (3,), or a (J, 3) array in ``skeleton`` joint order [m].
            skeleton: overrides the constructor's skeleton for arrays.

        Raises:
            ValueError: a missing skeleton for an array, a wrong shape, missing joints, non-finite positions.
        """
        if isinstance(keypoints, Mapping):
            points = {name: np.asarray(p, dtype=np.float64) for name, p in keypoints.items()}
        else:
            skeleton = skeleton or self.skeleton
            if skeleton is None:
                raise ValueError("a (J, 3) keypoint array needs a skeleton (constructor or call argument)")
            self._check_skeleton(skeleton)
            array = np.asarray(keypoints, dtype=np.float64)
            if array.shape != (skeleton.num_joints, 3):
                raise ValueError(f"keypoints must have shape ({skeleton.num_joints}, 3) for skeleton "
                                 f"{skeleton.name!r}, got {array.shape}")
            points = dict(zip(skeleton.joint_names, array))
        missing = [n for n in self.mapping.joints if n not in points]
        if missing:
            raise ValueError(f"keypoints lack joints the avatar map needs: {', '.join(missing)}")
        bad = [n for n in self.mapping.joints if points[n].shape != (3,) or not np.isfinite(points[n]).all()]
        if bad:
            raise ValueError(f"keypoints must be finite (3,) positions [m]; bad: {', '.join(bad)}")
        return points

    def scaled_targets(self, keypoints_world: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Avatar site → (3,) scaled world target [m] for checked keypoints (see :func:`scale_keypoints`)."""
        scaled = scale_keypoints(keypoints_world, self.lengths, self.mapping, ground_z=self.ground_z,
                                 offset_world=self.offset_world)
        site_of = self.mapping.site_of
        return {site_of[name]: point for name, point in scaled.items()}

    def retarget(self, keypoints: Mapping[str, npt.ArrayLike] | npt.ArrayLike, skeleton: Skeleton | None = None,
                 *, iterations: int | None = None) -> AvatarCommand:
        """Avatar joint targets for one frame of human keypoints.

        Args:
            keypoints: {joint name: (3,)} or (J, 3) world positions of the human [m].
            skeleton: the skeleton of a (J, 3) array, if not given at construction.
            iterations: IK iterations for this call (default: ``settle_iterations`` cold, ``iterations`` warm).

        Returns:
            Joint targets, ctrl, pelvis pose, scaled targets and the mean keypoint error [m].

        Raises:
            ValueError: see :meth:`keypoint_dict`.
        """
        points = self.keypoint_dict(keypoints, skeleton)
        targets = self.scaled_targets(points)
        root_site = self.mapping.site_of[self.mapping.root]
        rotation = _pelvis_rotation(points, self.mapping.pelvis_axes) if self.mapping.pelvis_axes else None
        for site, task in self._tasks.items():
            R_world_from_site = self._R_rest_root if rotation is None else rotation @ self._R_rest_root
            task.set_target(mink.SE3.from_rotation_and_translation(
                mink.SO3.from_matrix(R_world_from_site), targets[site]))
            if site == root_site:
                task.set_orientation_cost(0.0 if rotation is None else self.pelvis_orientation_cost)
        if iterations is None:
            iterations = self.iterations if self._warm else self.settle_iterations
        tasks = [*self._tasks.values(), self._posture]
        steps = _iterate(self.configuration, tasks, self._limits, iterations, self.damping, lambda: False,
                         self.step_tolerance)
        self._warm = True
        return self._command(targets, steps)

    def _command(self, targets: dict[str, np.ndarray], steps: int) -> AvatarCommand:
        q = self.configuration.q
        joint_targets = q[self._act_qadr]
        data = self.configuration.data  # of the kinematic copy
        error_targets = {s: targets[s] for s in self.mapping.error_sites}
        return AvatarCommand(
            joint_targets=joint_targets,
            ctrl=_ctrl_for(self.model, self.data.ctrl, self._act, joint_targets),
            qpos=self._copy.to_full(q, self.data.qpos),
            pelvis_pos_world=np.array(data.xpos[self._root_body]),
            pelvis_quat_world=np.array(data.xquat[self._root_body]),
            targets_world=targets,
            error=keypoint_error(self.ik_model, data, error_targets),
            iterations=steps,
        )
