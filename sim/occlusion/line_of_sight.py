"""What cameras can see: :class:`LineOfSight` (ray casts in the MuJoCo scene), :class:`Camera` (a field of
view and range, fixed or on a body) and :class:`Cameras` (several of them, with line of sight)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np

from sim.human import VISUAL_GEOM_GROUP
from sim.human_replay import HumanLayout
from sim.occlusion.stages import Observation, Stage

# mj_multiRay group filter: every geom group but the visual-only one takes part in line-of-sight tests.
OCCLUDING_GEOM_GROUPS = tuple(int(g != VISUAL_GEOM_GROUP) for g in range(mujoco.mjNGROUP))


class LineOfSight(Stage):
    """A joint is visible only if the ray from the camera to it meets nothing before the flesh around it.

    One ``mujoco.mj_multiRay`` call per step casts a ray from the camera to every joint (static geoms
    included, groups filtered by ``geomgroup``: by default all but the visual-only group 3). A ray stops at
    its first hit; the joint is visible if there is no hit or if the hit lies at least ``joint distance -
    joint radius - margin_m`` from the camera: the joint sits inside its own capsules
    (:attr:`HumanLayout.joint_radius`), so a ray that reaches them there has reached the joint. A hit on the
    joint's own limb gets the wider tolerance ``self_margin_m`` instead: a tracker that sees the surface of
    the limb next to a joint (the toes in front of the ball of the foot, the back of a hand turned to the
    camera) has the joint. Anything hit earlier hides it: the robot, scene objects, other limbs and
    (``self_occlusion``, the default) the joint's own limb beyond that tolerance, e.g. a hand seen past its
    own forearm. With ``self_occlusion = False`` any hit on the joint's own limb counts as visible (the rule
    before self-occlusion was modelled). Geoms with alpha 0 are invisible to MuJoCo's rays.

    Reads the current ``data`` (run ``mj_kinematics`` first; :meth:`HumanReplay.set_time` does).

    Args:
        model: the compiled scene with the human.
        data: its state.
        layout: the human in that model (:meth:`HumanLayout.from_model`).
        camera_pos_world: (3,) camera position [m]; settable later through the attribute.
        geomgroup: include flag per geom group (``mjNGROUP`` values of 0 or 1).
        margin_m: extra tolerance on the joint's depth inside its flesh [m].
        self_occlusion: whether the joint's own limb can hide it.
        self_margin_m: the tolerance for a hit on the joint's own limb, beyond the joint's radius [m].
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, layout: HumanLayout,
                 camera_pos_world: np.ndarray | Sequence[float], *,
                 geomgroup: Sequence[int] = OCCLUDING_GEOM_GROUPS, margin_m: float = 0.01,
                 self_occlusion: bool = True, self_margin_m: float = 0.08) -> None:
        super().__init__()
        if len(geomgroup) != mujoco.mjNGROUP or any(g not in (0, 1) for g in geomgroup):
            raise ValueError(f"LineOfSight: geomgroup must be {mujoco.mjNGROUP} flags of 0 or 1, got {geomgroup}")
        self.model, self.data, self.layout = model, data, layout
        self.camera_pos_world = np.asarray(camera_pos_world, dtype=np.float64)
        if self.camera_pos_world.shape != (3,):
            raise ValueError(f"LineOfSight: camera_pos_world must be (3,) [m], got {self.camera_pos_world.shape}")
        self.geomgroup = np.asarray(geomgroup, dtype=np.uint8)
        self.margin_m = float(margin_m)
        self.self_occlusion = bool(self_occlusion)
        self.self_margin_m = float(self_margin_m)
        joints = layout.skeleton.num_joints
        self._geom_id = np.zeros(joints, dtype=np.int32)
        self._dist = np.zeros(joints)
        self.depth_m = np.full(joints, np.nan)  # distance of each joint to the camera at the last call [m]

    def reset(self, rng: np.random.Generator) -> None:
        super().reset(rng)  # deterministic: the generator is never used

    def visible_from_camera(self, positions_world: np.ndarray) -> np.ndarray:
        """(J,) bool: which of the points (J, 3) [m] the camera sees, by the rule in the class docstring."""
        return self.visible_from(self.camera_pos_world, positions_world)

    def visible_from(self, origin_world: np.ndarray, positions_world: np.ndarray, body_exclude: int = -1) -> np.ndarray:
        """(J,) bool: which of the points (J, 3) [m] a camera at ``origin_world`` sees; ``body_exclude``: a body
        whose geoms the rays pass through (the one a camera is mounted on), -1 for none."""
        delta = np.asarray(positions_world, dtype=np.float64) - origin_world
        distance = np.linalg.norm(delta, axis=-1)
        direction = delta / np.maximum(distance, 1e-12)[:, None]  # unit rays: hit distances come back in [m]
        mujoco.mj_multiRay(self.model, self.data, np.asarray(origin_world, dtype=np.float64), direction.reshape(-1),
                           self.geomgroup, True, body_exclude, self._geom_id, self._dist, None, len(distance),
                           mujoco.mjMAXVAL)
        no_hit = self._geom_id < 0
        hit_limb = np.where(no_hit, -1, self.layout.geom_limb[np.maximum(self._geom_id, 0)])
        own_limb = hit_limb == self.layout.joint_limb
        before_joint = distance - self._dist - self.layout.joint_radius  # how far before the joint's flesh [m]
        visible = no_hit | (before_joint <= self.margin_m)
        visible |= own_limb & ((before_joint <= self.self_margin_m) | (not self.self_occlusion))
        self.depth_m = distance
        return visible

    def __call__(self, t: float, positions: np.ndarray, visible: np.ndarray) -> Observation:
        return Observation(positions.copy(), visible & self.visible_from_camera(positions))


class Camera:
    """A camera that sees joints inside its field of view and range, fixed in the world or on a body.

    The optical axis runs from ``pos`` to ``target``; the image's horizontal axis is kept level (normal to
    the axis and to world +z; if the axis is vertical, the mount body's x axis is used). A point is in view
    if it lies in front of the camera, within ``fov_deg = (horizontal, vertical)`` of the axis (a pinhole's
    rectangular frustum) and between ``range_m = (near, far)``.

    Args:
        name: the camera's name (``steps.csv`` columns ``seen_by_<name>``).
        pos: (3,) position [m], in the world frame, or in ``body``'s frame when it is mounted.
        target: (3,) the point it looks at [m], in the same frame.
        body: the body id it is mounted on (-1: fixed in the world); its geoms do not block its rays.
        fov_deg: (horizontal, vertical) full field of view [deg], each in (0, 180), or None (no limit).
        range_m: (near, far) distances it sees between [m].
        pixel_noise_px: image-plane noise σ [pixels]; with ``width_px`` and the horizontal field of view it
            becomes a position noise σ that grows with depth, ``depth · pixel_noise_px · 2 tan(h / 2) / width_px``.
        width_px: image width [pixels].
    """

    def __init__(self, name: str, pos: np.ndarray, target: np.ndarray, body: int = -1, fov_deg: tuple[float, float] | None = None,
                 range_m: tuple[float, float] = (0.0, math.inf), pixel_noise_px: float = 0.0,
                 width_px: int = 640) -> None:
        self.name, self.body = name, int(body)
        self.pos, self.target = np.asarray(pos, dtype=np.float64), np.asarray(target, dtype=np.float64)
        if self.pos.shape != (3,) or self.target.shape != (3,) or np.allclose(self.pos, self.target):
            raise ValueError(f"camera {name!r}: pos and target must be two different (3,) points [m]")
        if fov_deg is not None and not all(0.0 < f < 180.0 for f in fov_deg):
            raise ValueError(f"camera {name!r}: fov_deg must be (horizontal, vertical) in (0, 180) deg, got {fov_deg}")
        near, far = range_m
        if not 0.0 <= near < far:
            raise ValueError(f"camera {name!r}: range_m must be (near, far) with 0 <= near < far [m], got {range_m}")
        if pixel_noise_px < 0 or (pixel_noise_px > 0 and fov_deg is None) or width_px < 1:
            raise ValueError(f"camera {name!r}: pixel_noise_px must be >= 0 and needs fov_deg and width_px >= 1")
        self.half_tan = None if fov_deg is None else np.tan(np.radians(np.asarray(fov_deg, dtype=float)) / 2.0)
        self.range_m = (float(near), float(far))
        self.noise_per_m = 0.0 if fov_deg is None else pixel_noise_px * 2.0 * self.half_tan[0] / width_px

    def pose(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and rotation (3, 3), columns (right, up, forward), at the current ``data``."""
        if self.body < 0:
            origin, target, fallback = self.pos, self.target, np.array([1.0, 0.0, 0.0])
        else:
            xpos, xmat = data.xpos[self.body], data.xmat[self.body].reshape(3, 3)
            origin, target, fallback = xpos + xmat @ self.pos, xpos + xmat @ self.target, xmat[:, 0]
        forward = (target - origin) / np.linalg.norm(target - origin)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        if np.linalg.norm(right) < 1e-6:
            right = np.cross(forward, np.cross(fallback, forward))
        right /= np.linalg.norm(right)
        return origin, np.column_stack([right, np.cross(right, forward), forward])

    def in_view(self, points: np.ndarray, origin: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """(J,) bool: which points (J, 3) [m] are inside the frustum and the range of a camera at that pose."""
        local = (np.asarray(points) - origin) @ rotation  # (x right, y up, z forward)
        distance = np.linalg.norm(local, axis=-1)
        inside = (distance >= self.range_m[0]) & (distance <= self.range_m[1])
        if self.half_tan is not None:
            depth = local[:, 2]
            inside &= (depth > 0) & (np.abs(local[:, 0]) <= self.half_tan[0] * depth) \
                & (np.abs(local[:, 1]) <= self.half_tan[1] * depth)
        return inside


class Cameras(Stage):
    """Several cameras: a joint is visible if at least one camera has it in view and (with line of sight)
    an unobstructed ray to it (the :class:`LineOfSight` rule, from that camera, through its mount body).

    After each call, ``seen_by`` (C, J) says which camera saw which joint, ``depth_m`` (J,) the distance to
    the nearest camera that saw it (NaN where none did) and ``pixel_sigma_m`` (J,) that camera's image-plane
    noise at that depth (:attr:`Camera.noise_per_m`); a noise stage can read them (:class:`GaussianNoise`).
    """

    def __init__(self, cameras: Sequence[Camera], data: mujoco.MjData, line_of_sight: LineOfSight | None) -> None:
        super().__init__()
        if not cameras:
            raise ValueError("Cameras: at least one camera")
        self.cameras, self.data, self.line_of_sight = list(cameras), data, line_of_sight
        self.seen_by = np.zeros((len(self.cameras), 0), dtype=bool)
        self.depth_m = np.zeros(0)
        self.pixel_sigma_m = np.zeros(0)

    def reset(self, rng: np.random.Generator) -> None:
        super().reset(rng)  # deterministic: the generator is never used

    def __call__(self, t: float, positions: np.ndarray, visible: np.ndarray) -> Observation:
        seen, depth, per_m = [], [], []
        for camera in self.cameras:
            origin, rotation = camera.pose(self.data)
            sees = camera.in_view(positions, origin, rotation)
            if self.line_of_sight is not None:
                sees &= self.line_of_sight.visible_from(origin, positions, camera.body)
            seen.append(sees)
            depth.append(np.where(sees, np.linalg.norm(positions - origin, axis=-1), np.inf))
            per_m.append(camera.noise_per_m)
        self.seen_by, depth = np.array(seen), np.array(depth)
        nearest = np.argmin(depth, axis=0)
        joints = np.arange(positions.shape[0])
        self.depth_m = np.where(self.seen_by.any(axis=0), depth[nearest, joints], np.nan)
        self.pixel_sigma_m = np.nan_to_num(self.depth_m) * np.asarray(per_m)[nearest]
        return Observation(positions.copy(), visible & self.seen_by.any(axis=0))
