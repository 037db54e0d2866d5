"""The arm retargeter: a hand target → the arm's joint targets, by mink IK on the simulation's own model
(attribute ``ik_model``), so that its collision limit sees the human, the object and the table where the
simulation has them; its QP moves the arm's joints only (mink builds it on the whole model, the held
degrees of freedom are dropped before the solver: a replayed human adds about 100). Tasks ``FrameTask`` +
``PostureTask``, limits ``ConfigurationLimit``, ``VelocityLimit`` and ``CollisionAvoidanceLimit`` when
given; each call warm-starts from the previous solution. Outputs are joint targets for position actuators
(``ctrl = q / gear``); the simulation's ``data`` is only read.

With ``track_feedback`` the targets track the measured joints: each joint's target stays within its lead
(velocity limit × the servo's time constant, :func:`sim.ik.servo_time_constants`) of where the joint is, so
that the servo, which drives a joint at about lead / τ, stays within the limit; the clipped targets are the
next call's warm start, so the IK cannot run ahead of the arm. Without it (the default) the IK is open loop:
a blocked or lagging arm lets the targets run up to radians ahead, and the servo then catches up faster than
the limit (issue 34).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import NamedTuple

import mink
import mujoco
import numpy as np
import numpy.typing as npt

from sim.ik import (
    ACTUATED_JOINT_TYPES,
    IK_DT,
    actuated_joints,
    as_point,
    chain_joints,
    ctrl_for,
    in_subtree,
    iterate,
    joint_actuators,
    kinematics_at,
    name_id,
    servo_time_constants,
    site_id,
    unit_quat,
)

__all__ = ["ArmCommand", "ArmRetargeter"]

_GRIPPER_WORDS = {"open": 1.0, "closed": 0.0, "close": 0.0}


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
        track_feedback: whether :meth:`solve` keeps the targets within :attr:`target_lead` of the measured joints.
        max_speed_mps: with ``track_feedback``, the fastest any arm geom may be driven [m/s] (None: no cap).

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
        track_feedback: bool = False,
        max_speed_mps: float | None = None,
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
            track_feedback: keep each joint target within :attr:`target_lead` of the measured joint, and
                warm-start the next call from the targets so clipped (needs ``velocity_limits``).
            max_speed_mps: with ``track_feedback``, also shorten the leads so that no geom of the arm moves
                faster than this [m/s] (:meth:`lead_bounded`); None: the joint limits alone.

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
        self._site = site_id(model, ee_site)
        chain = chain_joints(ik, int(ik.site_bodyid[self._site]))
        if len(chain) < 2:
            raise ValueError(f"site {ee_site!r} has {len(chain)} joints between it and the world; an arm needs 2+")
        self._arm = chain
        grip = self._gripper_joint_ids()
        self.arm_joints = tuple(ik.joint(j).name for j in chain)
        self.gripper_joints = tuple(ik.joint(j).name for j in grip)
        self._arm_qadr = ik.jnt_qposadr[chain]
        self._arm_act = joint_actuators(model, [model.joint(n).id for n in self.arm_joints])
        # A coupled gripper (one actuator, the other finger following through an equality) drives only the
        # finger joints that have an actuator of their own.
        grip_ids = [model.joint(n).id for n in self.gripper_joints]
        actuated = actuated_joints(model)
        driven = [] if gripper_actuator else [i for i, j in enumerate(grip_ids) if j in actuated]
        if grip_ids and not driven and not gripper_actuator:
            raise ValueError(f"gripper joints without a joint actuator: {', '.join(self.gripper_joints)}; "
                             f"name the actuator that drives them (gripper_actuator)")
        self._gripper_actuator = None
        if gripper_actuator:
            name, open_ctrl, closed_ctrl = gripper_actuator
            self._gripper_actuator = (name_id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, "actuator", model.nu, name),
                                      float(open_ctrl), float(closed_ctrl))
        self._grip_driven = np.array(driven, dtype=int)
        self._grip_act = joint_actuators(model, [grip_ids[i] for i in driven])
        self._grip_range = ik.jnt_range[grip].copy()
        self.iterations, self.position_tolerance, self.damping = iterations, position_tolerance, damping
        self.orientation_tolerance = orientation_tolerance
        self._orientation_active = False
        self.orientation_cost = orientation_cost
        arm_dofs = ik.jnt_dofadr[chain]
        limited = [j for j in range(ik.njnt) if ik.jnt_limited[j] and int(ik.jnt_type[j]) in ACTUATED_JOINT_TYPES]
        self._limited_qadr, self._limited_range = ik.jnt_qposadr[limited], ik.jnt_range[limited]
        self.configuration = mink.Configuration(ik, self._ik_qpos(data.qpos, data.qpos))
        self._follow_mocap()
        self.configuration.update()
        self._ee_task = mink.FrameTask(ee_site, "site", position_cost=position_cost, orientation_cost=0.0,
                                       lm_damping=0.1)
        posture_costs = np.zeros(ik.nv)
        posture_costs[arm_dofs] = posture_cost
        self._posture = mink.PostureTask(ik, cost=posture_costs)
        self._posture.set_target(np.array(data.qpos if posture_qpos is None else posture_qpos, dtype=np.float64))
        # IK moves the arm only: the human, the object and the fingers stay where the simulation has them.
        self.arm_dofs = np.asarray(arm_dofs, dtype=int)
        self._limits = [mink.ConfigurationLimit(ik)]
        self._velocity_limits = None if velocity_limits is None else np.asarray(velocity_limits, dtype=float)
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
        self.track_feedback, self.max_speed_mps = bool(track_feedback), max_speed_mps
        if self.track_feedback:
            self.target_lead  # checked now: velocity limits and position servos  # noqa: B018

    # -- structure --

    @property
    def tasks(self) -> list[mink.Task]:
        """The IK's tasks: the end-effector frame task (its target set by :meth:`solve`) and the posture."""
        return [self._ee_task, self._posture]

    @property
    def limits(self) -> list[mink.Limit]:
        """The IK's limits: joint ranges, the velocity limits if given, the collision avoidance pairs."""
        return list(self._limits)


    def _gripper_joint_ids(self) -> list[int]:
        """Slide joints in the subtree of the end effector's body."""
        ik = self.ik_model
        ee_body = int(ik.site_bodyid[self._site])
        return [j for j in range(ik.njnt) if in_subtree(ik, int(ik.jnt_bodyid[j]), ee_body)
                and int(ik.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_SLIDE)]

    def _measure_reach(self) -> float:
        """Sum of distances between successive joint anchors (from the shoulder) and the site [m]."""
        data = kinematics_at(self.ik_model, self.configuration.q)
        points = [data.xanchor[j] for j in self._arm[1:]] + [data.site_xpos[self._site]]
        return float(sum(np.linalg.norm(b - a) for a, b in zip(points[:-1], points[1:])))

    def reach_center_world(self) -> np.ndarray:
        """(3,) centre of the reach sphere: the shoulder joint's anchor at the current solution [m]."""
        return np.array(self.configuration.data.xanchor[self._arm[1]])

    # -- solving --

    def reset(self, qpos: npt.ArrayLike | None = None) -> None:
        """Restart the warm start from ``qpos`` (nq,), or from the simulation's current ``data.qpos``."""
        qpos = self.data.qpos if qpos is None else qpos
        self._follow_mocap()
        self.configuration.update(self._ik_qpos(qpos, qpos))

    def _follow_mocap(self) -> None:
        """The IK's copy of the world takes the simulation's mocap poses (a kinematic human, a held object's
        holder): the collision limits must see them where they are, and ``update`` only sets qpos."""
        self.configuration.data.mocap_pos[:] = self.data.mocap_pos
        self.configuration.data.mocap_quat[:] = self.data.mocap_quat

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
        target = as_point(target_pos_world, "target_pos_world")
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
        placing: bool = False,
    ) -> ArmCommand:
        """Joint targets that bring the end effector to a world target.

        Args:
            target_pos_world: (3,) end-effector position target [m].
            target_quat_world: optional (4,) end-effector orientation target (w, x, y, z); None leaves the
                orientation free.
            gripper: "open", "closed" or an opening fraction in [0, 1].
            iterations: IK iterations for this call (default: the constructor's).
            placing: the pose is for placing the arm (set as its joints, as at an episode's start), not for
                moving it: the targets are not bounded by ``track_feedback``'s lead.

        Returns:
            The command; ``clamped`` says whether the target was moved onto the reach sphere.

        Raises:
            ValueError: a non-finite or malformed target, a bad gripper command.
        """
        self._follow_mocap()
        self.configuration.update(self._ik_qpos(self.configuration.q, self.data.qpos))
        target, clamped = self.clamp(target_pos_world)
        gripper_targets = self.gripper_targets(gripper)
        if target_quat_world is None:
            rotation = mink.SO3.identity()
            self._ee_task.set_orientation_cost(0.0)
        else:
            rotation = mink.SO3(wxyz=unit_quat(target_quat_world, "target_quat_world"))
            self._ee_task.set_orientation_cost(self.orientation_cost)
        self._ee_task.set_target(mink.SE3.from_rotation_and_translation(rotation, target))
        self._orientation_active = target_quat_world is not None
        steps = iterate(self.configuration, self.tasks, self._limits,
                         self.iterations if iterations is None else iterations, self.damping, self._converged, 1e-7,
                         self.arm_dofs)
        joint_targets = self.configuration.q[self._arm_qadr]
        if self.track_feedback and not placing:
            joint_targets = self.lead_bounded(joint_targets, self.max_speed_mps)
            self._commit(joint_targets)
        ctrl = self.with_gripper(ctrl_for(self.model, self.data.ctrl, self._arm_act, joint_targets), gripper)
        return ArmCommand(joint_targets, gripper_targets, ctrl, target, clamped, self._position_error(), steps,
                          self._collision_engaged())

    @functools.cached_property
    def target_lead(self) -> np.ndarray:
        """(n_arm,) the most a joint target may lead its measured joint [rad]: velocity limit × servo time
        constant, the lag at which the joint's position servo drives it at its limit.

        Raises:
            ValueError: no velocity limits were given, or an arm actuator is not a position servo.
        """
        if self._velocity_limits is None:
            raise ValueError("a target lead needs the arm's velocity_limits (and control_dt)")
        return self._velocity_limits * self._servo_tau

    @functools.cached_property
    def _servo_tau(self) -> np.ndarray:
        """(n_arm,) the arm servos' time constants [s] (:func:`sim.ik.servo_time_constants`)."""
        return servo_time_constants(self.model, self._arm_act)

    def lead_bounded(self, joint_targets: npt.ArrayLike, max_speed_mps: float | None = None) -> np.ndarray:
        """(n_arm,) arm joint targets [rad] clipped to the measured joints ± :attr:`target_lead`; with
        ``max_speed_mps``, every lead then shortened by one factor so that no geom of the arm (its centre, as
        :class:`sim.safety.SafetyMonitor` measures it) moves faster than ``max_speed_mps`` [m/s] at the
        joint velocities the servos drive towards, lead / τ."""
        measured = self.data.qpos[self._arm_qadr]
        lead = np.clip(np.asarray(joint_targets, dtype=float) - measured, -self.target_lead, self.target_lead)
        if max_speed_mps is not None:
            speed = float(np.linalg.norm(self._geom_jacobians() @ (lead / self._servo_tau), axis=1).max())
            if speed > max_speed_mps:
                lead *= max_speed_mps / speed
        return measured + lead

    def _geom_jacobians(self) -> np.ndarray:
        """(geoms, 3, n_arm) the translational Jacobians of the arm's geom centres in the simulation now."""
        jac = np.zeros((len(self._arm_geoms), 3, self.model.nv))
        for row, geom in zip(jac, self._arm_geoms):
            mujoco.mj_jac(self.model, self.data, row, None, self.data.geom_xpos[geom], self.model.geom_bodyid[geom])
        return jac[:, :, self.arm_dofs]

    @functools.cached_property
    def _arm_geoms(self) -> list[int]:
        """The geoms the arm's joints move: those on the bodies below its first joint."""
        root = int(self.model.jnt_bodyid[self._arm[0]])
        return [g for g in range(self.model.ngeom) if in_subtree(self.model, int(self.model.geom_bodyid[g]), root)]

    def _commit(self, joint_targets: np.ndarray) -> None:
        """Make ``joint_targets`` the IK's configuration: what is commanded is the next call's warm start."""
        q = self.configuration.q
        q[self._arm_qadr] = joint_targets
        self.configuration.update(q)

    def _collision_engaged(self) -> bool:
        return any(np.isfinite(limit.compute_qp_inequalities(self.configuration, IK_DT).h).any()
                   for limit in self.collision_limits)

    def with_gripper(self, ctrl: np.ndarray, gripper: str | float) -> np.ndarray:
        """A copy of the ctrl vector with the gripper's actuators set for "open", "closed" or a fraction."""
        ctrl = ctrl_for(self.model, ctrl, self._grip_act, self.gripper_targets(gripper)[self._grip_driven])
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


