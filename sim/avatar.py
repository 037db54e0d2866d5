"""The avatar retargeter: human keypoints → the avatar's joint targets, by mink IK on a kinematic copy of
the avatar (its body subtree copied out of the model: bodies, joints, sites, no geoms).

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

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import mink
import mujoco
import numpy as np
import numpy.typing as npt

from sim.ik import (
    ACTUATED_JOINT_TYPES,
    KinematicCopy,
    as_point,
    body_id,
    ctrl_for,
    iterate,
    joint_actuators,
    kinematics_at,
    site_id,
)
from unimask.skeleton import Skeleton

__all__ = ["H36M_AVATAR_MAP", "AvatarCommand", "AvatarMap", "AvatarRetargeter", "avatar_segment_lengths",
           "keypoint_error", "scale_keypoints"]

_MIN_BONE_M = 1e-6  # shorter human bones keep their (unscaled) offset [m]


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
    data = kinematics_at(model, model.qpos0)
    site_of = mapping.site_of
    pos = {s: data.site_xpos[site_id(model, s)] for s in set(site_of.values())}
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
        np.linalg.norm(data.site_xpos[site_id(model, site)] - as_point(target, f"target of site {site!r}"))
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
        self._copy = KinematicCopy(model, body_id(model, root_body))
        self.ik_model = ik = self._copy.model
        self.lengths = avatar_segment_lengths(ik, mapping)  # also checks that the map's sites exist
        actuated = [j for j in range(ik.njnt) if int(ik.jnt_type[j]) in ACTUATED_JOINT_TYPES]
        if not actuated:
            raise ValueError(f"body {root_body!r} has no hinge or slide joints below it")
        self.actuated_joints = tuple(ik.joint(j).name for j in actuated)
        self._act_qadr = ik.jnt_qposadr[actuated]
        self._act = joint_actuators(model, [model.joint(n).id for n in self.actuated_joints])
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
        rest = kinematics_at(ik, ik.qpos0)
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
        steps = iterate(self.configuration, tasks, self._limits, iterations, self.damping, lambda: False,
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
            ctrl=ctrl_for(self.model, self.data.ctrl, self._act, joint_targets),
            qpos=self._copy.to_full(q, self.data.qpos),
            pelvis_pos_world=np.array(data.xpos[self._root_body]),
            pelvis_quat_world=np.array(data.xquat[self._root_body]),
            targets_world=targets,
            error=keypoint_error(self.ik_model, data, error_targets),
            iterations=steps,
        )

