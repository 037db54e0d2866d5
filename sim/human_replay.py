"""The replayed human on a compiled scene: where its parts are (:class:`HumanLayout`), the kinematic
replay of a clip (:class:`HumanReplay`), and its contacts. The model itself: :mod:`sim.human`."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import mujoco
import numpy as np

from sim.human import HUMAN_GEOM_GROUP, R_WORLD_FROM_SKEL, build_human_spec, joint_clusters, rot_z
from unimask.rotations import matrix_to_quat, slerp
from unimask.skeleton import LIMBS, Skeleton

__all__ = ["HumanLayout", "HumanReplay", "MotionClip", "human_contacts", "same_tree"]


# --- Reading the compiled model --------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class HumanLayout:
    """Where a human's bodies, joints and geoms sit in a compiled model.

    Attributes:
        skeleton: the tree the human was built from.
        name_prefix: its names' prefix.
        body_ids: (J,) body id per skeleton joint.
        mocap_ids: (J,) mocap index per joint of a kinematic human (:func:`attach_human`'s default); empty
            for the jointed tree.
        qpos_adr: (J,) first qpos index of each joint of the jointed tree (7 values for the root, 4 for a
            ball joint); empty for a kinematic human.
        dof_ids: (D,) every dof index of the jointed tree (6 + 3 (J - 1)); empty for a kinematic human.
        joint_limb: (J,) limb group index (into ``LIMBS``) per joint.
        geom_limb: (ngeom,) limb group index per model geom; -1 for geoms that are not this human's.
        joint_radius: (J,) radius [m] of the thickest human geom that has the joint (or a joint always
            coincident with it) on its axis' ends: how deep the joint sits inside its own flesh.
        limbs: the limb group names that the indices refer to.
    """

    skeleton: Skeleton
    name_prefix: str
    body_ids: np.ndarray
    mocap_ids: np.ndarray
    qpos_adr: np.ndarray
    dof_ids: np.ndarray
    joint_limb: np.ndarray
    geom_limb: np.ndarray
    joint_radius: np.ndarray
    limbs: tuple[str, ...] = LIMBS

    @classmethod
    def from_model(cls, model: mujoco.MjModel, skeleton: Skeleton, name_prefix: str = "human") -> HumanLayout:
        """Find the human named ``name_prefix`` (built by :func:`attach_human` from ``skeleton``) in ``model``."""
        body_ids = np.array([_body_id(model, f"{name_prefix}/{n}", name_prefix) for n in skeleton.joint_names])
        mocap_ids = model.body_mocapid[body_ids]
        none = np.zeros(0, dtype=int)
        if (mocap_ids >= 0).all():  # kinematic: no joints
            mocap_ids, qpos_adr, dof_ids = mocap_ids.astype(int), none, none
        else:
            mocap_ids = none
            qpos_adr = np.array([model.jnt_qposadr[model.body_jntadr[b]] for b in body_ids])
            dof_ids = np.concatenate([np.arange(model.body_dofadr[b], model.body_dofadr[b] + model.body_dofnum[b])
                                      for b in body_ids])
        joint_limb = np.array([LIMBS.index(limb) for limb in skeleton.limb_of_joints()])
        geom_limb, child_of_geom = _human_geoms(model, skeleton, name_prefix)
        radius = _joint_radius(model, skeleton, child_of_geom)
        return cls(skeleton, name_prefix, body_ids, mocap_ids, qpos_adr, dof_ids, joint_limb, geom_limb, radius)

    @property
    def kinematic(self) -> bool:
        """Whether the human is mocap bodies (posed, never simulated) rather than the jointed tree."""
        return len(self.mocap_ids) > 0


def _body_id(model: mujoco.MjModel, name: str, prefix: str) -> int:
    body_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
    if body_id < 0:
        prefixes = sorted({model.body(i).name.split("/")[0] for i in range(model.nbody) if "/" in model.body(i).name})
        raise KeyError(f"model has no body {name!r}; human prefixes in the model: {', '.join(prefixes) or 'none'} "
                       f"(was the human built from this skeleton with name_prefix={prefix!r}?)")
    return body_id


def _human_geoms(model: mujoco.MjModel, skeleton: Skeleton, prefix: str) -> tuple[np.ndarray, dict[int, int]]:
    """Limb index per model geom (-1 if not this human's) and the bone's child joint of each human geom."""
    geom_limb = np.full(model.ngeom, -1, dtype=int)
    child_of_geom: dict[int, int] = {}
    head = f"{prefix}/"
    for g in range(model.ngeom):
        name = model.geom(g).name
        if not name.startswith(head) or "/" not in name[len(head):]:
            continue
        limb, joint = name[len(head):].split("/", 1)
        if limb in LIMBS and joint in skeleton.joint_names:
            geom_limb[g] = LIMBS.index(limb)
            child_of_geom[g] = skeleton.index(joint)
    return geom_limb, child_of_geom


def _joint_radius(model: mujoco.MjModel, skeleton: Skeleton, child_of_geom: dict[int, int]) -> np.ndarray:
    cluster = joint_clusters(skeleton)
    cluster_radius = np.zeros(skeleton.num_joints)
    for g, child in child_of_geom.items():
        for j in (child, skeleton.parents[child]):
            cluster_radius[cluster[j]] = max(cluster_radius[cluster[j]], float(model.geom_size[g, 0]))
    return cluster_radius[cluster]


# --- Replay ----------------------------------------------------------------------------------------


class MotionClip(Protocol):
    """What :class:`HumanReplay` needs of a clip (a :class:`~unimask.data.synthetic.Clip`, a BVHMotion, ...)."""

    @property
    def fps(self) -> float: ...  # [Hz]

    @property
    def local_rot(self) -> np.ndarray: ...  # (T, J, 3, 3)

    @property
    def root_pos(self) -> np.ndarray: ...  # (T, 3) [m], skeleton frame


class HumanReplay:
    """Kinematic replay of a clip on the MJCF human: the human follows the data, it is never simulated.

    :meth:`set_time` poses the human at any time and runs ``mj_kinematics``; call it every control step.
    A kinematic human (mocap bodies, :func:`attach_human`'s default) gets its bodies' world poses from
    forward kinematics of the jointed tree, run by MuJoCo on a model of the human alone, so both kinds stand
    in the same place; the jointed tree gets the pose in ``data.qpos`` (free root + ball joints) and its
    ``qvel`` zeroed (call it again after physics steps, which may nudge it on contact). Rotations are slerped
    between frames, the root is interpolated linearly, so any control rate works with any clip rate.

    Args:
        model: compiled model containing the human.
        data: its data.
        skeleton: the tree the human was built from (and the clip is on).
        clip: the motion, in the skeleton's y-up frame.
        name_prefix: the human's name prefix.
        position_world: (3,) placement of the clip's origin in the world [m].
        yaw: placement rotation about world +z [rad].
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, skeleton: Skeleton, clip: MotionClip, *,
                 name_prefix: str = "human", position_world: np.ndarray | tuple = (0.0, 0.0, 0.0),
                 yaw: float = 0.0) -> None:
        self.model, self.data, self.skeleton = model, data, skeleton
        self.layout = HumanLayout.from_model(model, skeleton, name_prefix)
        self.set_clip(clip)
        self._tree = _JointedTree(skeleton, name_prefix) if self.layout.kinematic else None
        posed = self.layout if self._tree is None else self._tree.layout
        adr = posed.qpos_adr
        self._root_qpos = adr[0] + np.arange(7)
        self._ball_qpos = (adr[1:, None] + np.arange(4)).reshape(-1)  # ball quaternions, joints 1..J-1
        self.place(position_world, yaw)

    def set_clip(self, clip: MotionClip) -> None:
        """Replay ``clip`` from now on (on the same skeleton: the MJCF human was built from its bone lengths)."""
        self._quat_body, self._root_skel = _replay_tracks(self.skeleton, clip)
        self.fps = float(clip.fps)

    @property
    def num_frames(self) -> int:
        return self._root_skel.shape[0]

    @property
    def duration(self) -> float:
        """Length of the clip [s] (frames / fps, as ``Clip.duration``); later times hold the last frame."""
        return self.num_frames / self.fps

    def place(self, position_world: np.ndarray | tuple, yaw: float = 0.0) -> None:
        """Set the placement: the clip's origin at ``position_world`` [m], turned by ``yaw`` [rad] about +z."""
        position = np.asarray(position_world, dtype=np.float64)
        if position.shape != (3,) or not np.isfinite(position).all() or not math.isfinite(yaw):
            raise ValueError(f"place: expected a finite (3,) position [m] and yaw [rad], got {position_world}, {yaw}")
        self.position_world, self.yaw = position, float(yaw)
        self._rot_world_from_skel = rot_z(yaw) @ R_WORLD_FROM_SKEL
        self._quat_yaw = np.array([math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)])

    def set_time(self, t: float) -> None:
        """Pose the human at time ``t`` [s] (clamped to the clip) and run kinematics (see the class docstring)."""
        quat_body, root_skel = self._sample(t)
        root_world = self.position_world + self._rot_world_from_skel @ root_skel
        root_quat = np.empty(4)
        mujoco.mju_mulQuat(root_quat, self._quat_yaw, quat_body[0])
        qpos = self.data.qpos if self._tree is None else self._tree.data.qpos
        qpos[self._root_qpos] = np.concatenate([root_world, root_quat])
        qpos[self._ball_qpos] = quat_body[1:].reshape(-1)
        if self._tree is None:
            self.data.qvel[self.layout.dof_ids] = 0.0
        else:
            self._tree.pose(self.data, self.layout.mocap_ids)
        mujoco.mj_kinematics(self.model, self.data)

    def joint_positions_world(self) -> np.ndarray:
        """(J, 3) joint positions [m] in the world, from ``data.xpos`` (valid after :meth:`set_time`)."""
        return self.data.xpos[self.layout.body_ids].copy()

    def _sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(J, 4) body quaternions and (3,) root position [m, skeleton frame] at time t [s]."""
        if not math.isfinite(t):
            raise ValueError(f"set_time: t must be finite [s], got {t}")
        frame = min(max(t * self.fps, 0.0), self.num_frames - 1.0)
        i0 = min(int(math.floor(frame + 1e-9)), self.num_frames - 1)  # snap to a frame a rounding error away
        i1 = min(i0 + 1, self.num_frames - 1)
        alpha = min(max(frame - i0, 0.0), 1.0)
        if alpha <= 1e-9:
            return self._quat_body[i0], self._root_skel[i0]
        quat = slerp(self._quat_body[i0], self._quat_body[i1], alpha)
        root = (1.0 - alpha) * self._root_skel[i0] + alpha * self._root_skel[i1]
        return quat, root


class _JointedTree:
    """The jointed human alone (no scene): MuJoCo's forward kinematics for a kinematic human's mocap bodies."""

    def __init__(self, skeleton: Skeleton, name_prefix: str) -> None:
        self.model = build_human_spec(skeleton, name_prefix=name_prefix, kinematic=False).compile()
        self.data = mujoco.MjData(self.model)
        self.layout = HumanLayout.from_model(self.model, skeleton, name_prefix)

    def pose(self, scene: mujoco.MjData, mocap_ids: np.ndarray) -> None:
        """Forward kinematics of the tree's qpos, written to the scene's mocap bodies."""
        mujoco.mj_kinematics(self.model, self.data)
        scene.mocap_pos[mocap_ids] = self.data.xpos[self.layout.body_ids]
        scene.mocap_quat[mocap_ids] = self.data.xquat[self.layout.body_ids]


def _replay_tracks(skeleton: Skeleton, clip: MotionClip) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame MuJoCo body quaternions (T, J, 4) and root positions (T, 3) [m] in the skeleton frame.

    A body's MuJoCo frame is the world image of its skeleton frame, composed with the fixed map:
    ``Q_j = A G_j R^T`` (A: placement rotation, R: :data:`R_WORLD_FROM_SKEL`), so the ball joint's rotation is
    ``R L_j R^T`` and the free joint's is ``Rz(yaw) R L_root R^T`` (the yaw is applied at replay).
    """
    clip_skeleton = getattr(clip, "skeleton", None)
    if clip_skeleton is not None and not same_tree(skeleton, clip_skeleton):
        raise ValueError(f"clip is on skeleton {clip_skeleton.name!r} ({clip_skeleton.num_joints} joints), the human "
                         f"on {skeleton.name!r} ({skeleton.num_joints} joints): names, parents or offsets differ")
    if getattr(clip, "frame_offsets", None) is not None:
        raise ValueError("clip has per-frame bone offsets (position channels on non-root joints); "
                         "the rigid MJCF human cannot replay it")
    local_rot = np.asarray(clip.local_rot, dtype=np.float64)
    root_pos = np.asarray(clip.root_pos, dtype=np.float64)
    joints = skeleton.num_joints
    if local_rot.ndim != 4 or local_rot.shape[1:] != (joints, 3, 3) or root_pos.shape != (local_rot.shape[0], 3):
        raise ValueError(f"clip has local_rot {local_rot.shape} and root_pos {root_pos.shape}; skeleton "
                         f"{skeleton.name!r} needs (T, {joints}, 3, 3) and (T, 3)")
    if local_rot.shape[0] == 0:
        raise ValueError("clip has no frames")
    if not (math.isfinite(clip.fps) and clip.fps > 0):
        raise ValueError(f"clip fps must be a positive number [Hz], got {clip.fps}")
    rot_body = R_WORLD_FROM_SKEL @ local_rot @ R_WORLD_FROM_SKEL.T
    return matrix_to_quat(rot_body), root_pos + skeleton.offsets[0]


def same_tree(a: Skeleton, b: Skeleton) -> bool:
    """Whether two skeletons agree in what the MJCF human is built from (the predicted subset may differ)."""
    return (a.joint_names == b.joint_names and a.parents == b.parents
            and np.allclose(a.offsets, b.offsets, atol=1e-9))


# --- Contacts --------------------------------------------------------------------------------------


def human_contacts(model: mujoco.MjModel, data: mujoco.MjData, *, name_prefix: str = "human") -> list[tuple[str, str]]:
    """Contacts between the human's geoms and any other geom, from ``data.contact`` (after collision detection).

    Returns:
        One ``(human_geom_name, other_geom_name)`` per active contact (unnamed geoms appear as ``geom<id>``).
    """
    head = f"{name_prefix}/"
    geom1, geom2 = data.contact.geom1, data.contact.geom2
    # only contacts with a geom of the human's group can be the human's (attach_human puts every one there)
    candidate = (model.geom_group[geom1] == HUMAN_GEOM_GROUP) | (model.geom_group[geom2] == HUMAN_GEOM_GROUP)
    pairs = []
    for g1, g2 in zip(geom1[candidate], geom2[candidate]):
        names = [model.geom(int(g)).name or f"geom{int(g)}" for g in (g1, g2)]
        human = [name.startswith(head) for name in names]
        if human[0] != human[1]:
            pairs.append((names[0], names[1]) if human[0] else (names[1], names[0]))
    return pairs
