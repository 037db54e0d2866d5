"""The IK plumbing the arm and avatar retargeters share (mink, the "daqp" QP solver): name lookups that
list the valid names, input checks, a kinematic copy of a body subtree, position-actuator controls, and
the differential-IK iteration, whose QP can be reduced to the degrees of freedom that IK moves.

One iteration is a full Gauss-Newton step: the QP's displacement is integrated whole (velocity ×
:data:`IK_DT`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import mink
import mujoco
import numpy as np
import numpy.typing as npt
import qpsolvers

__all__ = ["IK_DT", "IK_SOLVER", "ACTUATED_JOINT_TYPES", "KinematicCopy", "actuated_joints", "as_point", "body_id",
           "chain_joints", "ctrl_for", "in_subtree", "iterate", "joint_actuators", "kinematics_at", "name_id",
           "servo_time_constants", "site_id", "solve_on_dofs", "unit_quat"]

IK_SOLVER = "daqp"
IK_DT = 1.0  # [s]; only scales the IK velocity, which is integrated over it: one full step per iteration
ACTUATED_JOINT_TYPES = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))



# --- Name lookups and input checks -----------------------------------------------------------------


def name_id(model: mujoco.MjModel, obj: mujoco.mjtObj, kind: str, count: int, name: str) -> int:
    """Id of a named model object; the error lists the valid names of that kind."""
    idx = mujoco.mj_name2id(model, obj, name)
    if idx < 0:
        names = [mujoco.mj_id2name(model, obj, i) for i in range(count)]
        valid = ", ".join(n for n in names if n) or "(none)"
        raise ValueError(f"model has no {kind} {name!r}; {kind}s: {valid}")
    return idx


def site_id(model: mujoco.MjModel, name: str) -> int:
    return name_id(model, mujoco.mjtObj.mjOBJ_SITE, "site", model.nsite, name)


def body_id(model: mujoco.MjModel, name: str) -> int:
    return name_id(model, mujoco.mjtObj.mjOBJ_BODY, "body", model.nbody, name)


def as_point(value: npt.ArrayLike, what: str) -> np.ndarray:
    """A finite (3,) point [m]; ValueError naming ``what`` otherwise."""
    point = np.asarray(value, dtype=np.float64)
    if point.shape != (3,):
        raise ValueError(f"{what} must have shape (3,), got {point.shape}")
    if not np.isfinite(point).all():
        raise ValueError(f"{what} must be finite, got {point}")
    return point


def unit_quat(value: npt.ArrayLike, what: str) -> np.ndarray:
    """A finite, normalised (w, x, y, z) quaternion; ValueError otherwise."""
    quat = np.asarray(value, dtype=np.float64)
    norm = float(np.linalg.norm(quat)) if quat.shape == (4,) else 0.0
    if quat.shape != (4,) or not np.isfinite(quat).all() or norm < 1e-9:
        raise ValueError(f"{what} must be a finite, non-zero (w, x, y, z) quaternion, got {value}")
    return quat / norm


# --- Model structure -------------------------------------------------------------------------------


def chain_joints(model: mujoco.MjModel, body_id: int) -> list[int]:
    """Joints on the path from the world to ``body_id``, root first."""
    joints: list[int] = []
    while body_id > 0:
        start, num = model.body_jntadr[body_id], model.body_jntnum[body_id]
        joints[:0] = range(start, start + num) if num > 0 else []
        body_id = model.body_parentid[body_id]
    return joints


def actuated_joints(model: mujoco.MjModel) -> dict[int, int]:
    """Joint id → the actuator that drives it directly (trntype joint)."""
    return {int(model.actuator_trnid[a, 0]): a for a in range(model.nu)
            if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT}


def joint_actuators(model: mujoco.MjModel, joint_ids: Sequence[int]) -> list[int]:
    """For each joint, the actuator that drives it directly (trntype joint); ValueError if one has none."""
    by_joint = actuated_joints(model)
    missing = [model.joint(j).name for j in joint_ids if j not in by_joint]
    if missing:
        raise ValueError(f"joints without a joint actuator: {', '.join(missing)}")
    return [by_joint[j] for j in joint_ids]


def in_subtree(model: mujoco.MjModel, body: int, root: int) -> bool:
    """Whether ``body`` is ``root`` or one of its descendants."""
    while body > 0 and body != root:
        body = int(model.body_parentid[body])
    return body == root


def kinematics_at(model: mujoco.MjModel, qpos: np.ndarray) -> mujoco.MjData:
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    return data


_QPOS_WIDTH = {int(mujoco.mjtJoint.mjJNT_FREE): 7, int(mujoco.mjtJoint.mjJNT_BALL): 4,
               int(mujoco.mjtJoint.mjJNT_SLIDE): 1, int(mujoco.mjtJoint.mjJNT_HINGE): 1}
_MIN_MASS_KG, _MIN_INERTIA = 1e-3, 1e-6  # floors that keep massless bodies of a copy compilable


class KinematicCopy:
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
        rest = kinematics_at(model, model.qpos0)
        copies: dict[int, mujoco.MjsBody] = {}
        for body in range(root, model.nbody):
            if in_subtree(model, body, root):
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
    ref = float(model.qpos0[model.jnt_qposadr[j]]) if kind in ACTUATED_JOINT_TYPES else 0.0
    body.add_joint(name=name, type=mujoco.mjtJoint(kind), axis=model.jnt_axis[j], pos=model.jnt_pos[j],
                   range=model.jnt_range[j], limited=limited, ref=ref)


def ctrl_for(model: mujoco.MjModel, base_ctrl: np.ndarray, actuators: Sequence[int], q: np.ndarray) -> np.ndarray:
    """``base_ctrl`` with the position targets ``q`` written to ``actuators`` (ctrl = q / gear, clipped)."""
    ctrl = np.array(base_ctrl, dtype=np.float64)
    act = np.asarray(actuators, dtype=int)
    if act.size:
        ctrl[act] = q / model.actuator_gear[act, 0]
        limited = model.actuator_ctrllimited[act].astype(bool)
        lo, hi = model.actuator_ctrlrange[act].T
        ctrl[act] = np.where(limited, np.clip(ctrl[act], lo, hi), ctrl[act])
    return ctrl


def servo_time_constants(model: mujoco.MjModel, actuators: Sequence[int]) -> np.ndarray:
    """(n,) the time constant [s] of each joint's position servo: a joint that a servo drives at a steady speed
    lags its target by speed × τ, τ = (gear² kv + joint damping) / (gear² kp), from MuJoCo's
    ``force = kp (ctrl − gear q) − kv gear q̇`` (the inertia only shapes the way there).

    Raises:
        ValueError: an actuator that is not a position servo (fixed gain kp > 0, affine bias −kp on the length).
    """
    act = np.asarray(actuators, dtype=int)
    kp, kv = model.actuator_gainprm[act, 0], -model.actuator_biasprm[act, 2]
    servo = ((model.actuator_gaintype[act] == mujoco.mjtGain.mjGAIN_FIXED) & (kp > 0)
             & (model.actuator_biastype[act] == mujoco.mjtBias.mjBIAS_AFFINE)
             & np.isclose(model.actuator_biasprm[act, 1], -kp))
    if not servo.all():
        names = ", ".join(model.actuator(int(a)).name for a in act[~servo])
        raise ValueError(f"actuators {names} are not position servos (fixed gain kp > 0, bias -kp on the length)")
    gear2 = model.actuator_gear[act, 0] ** 2
    damping = model.dof_damping[model.jnt_dofadr[model.actuator_trnid[act, 0]]]
    return (gear2 * kv + damping) / (gear2 * kp)


def iterate(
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
            velocity = solve_on_dofs(configuration, tasks, limits, damping, dofs)
        configuration.integrate_inplace(velocity, IK_DT)
        if float(np.max(np.abs(velocity))) * IK_DT < step_tolerance:
            return i + 1
    return iterations


def solve_on_dofs(configuration: mink.Configuration, tasks: Sequence[mink.Task], limits: Sequence[mink.Limit],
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
