"""Observation models: what a perception system delivers of the true joint positions, one control step at a time.

Every model is a stage ``stage(t, positions, visible) -> Observation`` that takes the time [s], positions
(J, 3) [m] and a visibility mask (J,) and returns new ones; stages compose in an :class:`OcclusionPipeline`,
applied in the order given. Mask convention (the one :class:`unimask.online.StreamingPredictor` uses):
``True`` = visible. The pipeline's output holds NaN at hidden joints, so nothing hidden can leak.

Randomness: :meth:`OcclusionPipeline.reset` turns one seed into an independent ``numpy`` Generator per stage
(``SeedSequence.spawn``), so the same seed gives the same masks, and adding a stage leaves the other stages'
draws unchanged. Each stage draws the same amount every step, whatever its input.

Stages:

- :class:`JointDropout` (p): each joint hidden independently with probability p per step.
- :class:`LimbBursts` (p, mean_burst_s, groups, dt): each limb group hidden by a two-state Markov chain
  (see the class for the transition probabilities).
- :class:`LineOfSight` (model, data, layout, camera_pos_world): ray casts with ``mujoco.mj_multiRay``; geoms
  in :data:`sim.human.VISUAL_GEOM_GROUP` (3) never occlude; the joint's own limb does (self-occlusion).
  Put it first: it casts rays to the positions it receives.
- :class:`Cameras` (cameras, data, line_of_sight): several :class:`Camera` s, fixed or mounted on a body,
  with fields of view and ranges; a joint is visible if one of them sees it. Put it first, like LineOfSight.
- :class:`GaussianNoise` (sigma_m; optionally growing with depth, autoregressive in time),
  :class:`Outliers` (p, distance_m), :class:`LeftRightSwaps` (p, pairs): a tracker's errors.
- :class:`Delay` (delay_s, dt), :class:`FrameDrops` (p), :class:`NetworkJitter` (jitter_s, buffer_s):
  frames that arrive too late for the jitter buffer.

Example::

    pipeline = OcclusionPipeline([LineOfSight(model, data, layout, camera_pos_world),
                                  LimbBursts(0.1, 0.5, limb_groups(skeleton), dt=0.04),
                                  GaussianNoise(0.01), Delay(0.08, dt=0.04)], seed=3)
    observed_pos, visible = pipeline(t, replay.joint_positions_world())
"""

from __future__ import annotations

import math
import re
from collections import deque
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import mujoco
import numpy as np

from sim.human import VISUAL_GEOM_GROUP
from sim.human_replay import HumanLayout
from unimask.skeleton import Skeleton

__all__ = [
    "OCCLUDING_GEOM_GROUPS",
    "Delay",
    "FrameDrops",
    "GaussianNoise",
    "JointDropout",
    "Camera",
    "Cameras",
    "LeftRightSwaps",
    "LimbBursts",
    "LineOfSight",
    "NetworkJitter",
    "Observation",
    "OcclusionPipeline",
    "Outliers",
    "Stage",
    "limb_groups",
    "mirror_pairs",
]

# mj_multiRay group filter: every geom group but the visual-only one takes part in line-of-sight tests.
OCCLUDING_GEOM_GROUPS = tuple(int(g != VISUAL_GEOM_GROUP) for g in range(mujoco.mjNGROUP))


class Observation(NamedTuple):
    """One step's observation: positions (J, 3) [m] and visible (J,) bool (True = visible)."""

    positions: np.ndarray
    visible: np.ndarray


def limb_groups(skeleton: Skeleton) -> dict[str, tuple[int, ...]]:
    """Joint indices per limb group ("trunk", "left_arm", ...), from :meth:`Skeleton.limb_of_joints`."""
    groups: dict[str, list[int]] = {}
    for j, limb in enumerate(skeleton.limb_of_joints()):
        groups.setdefault(limb, []).append(j)
    return {limb: tuple(joints) for limb, joints in groups.items()}


def _check_probability(name: str, p: float, *, below_one: bool = False) -> float:
    upper_ok = p < 1.0 if below_one else p <= 1.0
    if not (math.isfinite(p) and p >= 0.0 and upper_ok):
        interval = "[0, 1)" if below_one else "[0, 1]"
        raise ValueError(f"{name}: probability must be in {interval}, got {p}")
    return float(p)


def _check_positive(name: str, value: float, unit: str) -> float:
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a positive number {unit}, got {value}")
    return float(value)


class Stage:
    """Base class of the observation models: ``reset(rng)`` once, then one call per control step."""

    def __init__(self) -> None:
        self._rng: np.random.Generator | None = None

    def reset(self, rng: np.random.Generator) -> None:
        """Forget all state and draw from ``rng`` from now on."""
        self._rng = rng

    @property
    def rng(self) -> np.random.Generator:
        if self._rng is None:
            raise RuntimeError(f"{type(self).__name__}: call reset(rng) first (an OcclusionPipeline does it)")
        return self._rng

    def __call__(self, t: float, positions: np.ndarray, visible: np.ndarray) -> Observation:
        """Args: t [s]; positions (J, 3) [m]; visible (J,) bool. Returns the new observation (fresh arrays)."""
        raise NotImplementedError


class JointDropout(Stage):
    """Each joint is hidden independently with probability ``p`` at every step."""

    def __init__(self, p: float) -> None:
        super().__init__()
        self.p = _check_probability("JointDropout", p)

    def __call__(self, t: float, positions: np.ndarray, visible: np.ndarray) -> Observation:
        kept = self.rng.random(visible.shape[0]) >= self.p
        return Observation(positions.copy(), visible & kept)


class FrameDrops(Stage):
    """The whole frame is hidden with probability ``p`` at every step (a dropped camera frame)."""

    def __init__(self, p: float) -> None:
        super().__init__()
        self.p = _check_probability("FrameDrops", p)

    def __call__(self, t: float, positions: np.ndarray, visible: np.ndarray) -> Observation:
        dropped = self.rng.random() < self.p
        return Observation(positions.copy(), visible & (not dropped))


class NetworkJitter(Stage):
    """Network delay jitter behind a jitter buffer: a frame whose extra delay exceeds the buffer is lost.

    Each frame's delay beyond the base latency is exponential with mean ``jitter_s``; the receiver plays
    frames out ``buffer_s`` after their nominal arrival (a jitter buffer, as real-time streams use), so a
    frame later than that never reaches it and the whole frame is hidden: P(lost) = exp(−buffer_s / jitter_s).
    The buffer's own delay is added to the pipeline's :class:`Delay` (see ``PerceptionConfig``).
    """

    def __init__(self, jitter_s: float, buffer_s: float) -> None:
        super().__init__()
        self.jitter_s = _check_positive("NetworkJitter: jitter_s", jitter_s, "[s]")
        if not (math.isfinite(buffer_s) and buffer_s >= 0.0):
            raise ValueError(f"NetworkJitter: buffer_s must be a non-negative number [s], got {buffer_s}")
        self.buffer_s = float(buffer_s)

    def __call__(self, t: float, positions: np.ndarray, visible: np.ndarray) -> Observation:
        late = self.rng.exponential(self.jitter_s) > self.buffer_s
        return Observation(positions.copy(), visible & (not late))


class GaussianNoise(Stage):
    """Adds Gaussian noise [m] to every coordinate: i.i.d. N(0, sigma_m²) by default.

    Optionally the noise grows with depth and is correlated in time, as a body tracker's is:

    - ``per_m``: σ of a joint is ``sigma_m + per_m · depth`` plus the observing camera's image-plane noise at
      that depth, both read from ``depth_source`` (a :class:`Cameras` or :class:`LineOfSight` stage earlier
      in the pipeline: its ``depth_m``, and ``pixel_sigma_m`` when it has one);
    - ``correlation_s``: a first-order autoregressive process per coordinate, e_t = ρ e_(t-1) + √(1 - ρ²) ε_t
      with ρ = exp(-dt / correlation_s), so the noise keeps its σ and decorrelates over ``correlation_s``.

    Each step draws one standard normal per coordinate whatever the options, so the defaults give exactly
    the i.i.d. noise.
    """

    def __init__(self, sigma_m: float, *, per_m: float = 0.0, depth_source: Stage | None = None,
                 correlation_s: float = 0.0, dt: float = 0.04) -> None:
        super().__init__()
        for name, value in (("sigma_m", sigma_m), ("per_m", per_m), ("correlation_s", correlation_s)):
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"GaussianNoise: {name} must be a non-negative number, got {value}")
        if per_m > 0 and depth_source is None:
            raise ValueError("GaussianNoise: per_m needs a depth_source (a Cameras or LineOfSight stage)")
        self.sigma_m, self.per_m, self.depth_source = float(sigma_m), float(per_m), depth_source
        self.rho = math.exp(-_check_positive("GaussianNoise: dt", dt, "[s]") / correlation_s) if correlation_s else 0.0
        self._state: np.ndarray | None = None

    def reset(self, rng: np.random.Generator) -> None:
        super().reset(rng)
        self._state = None

    def sigma(self, joints: int) -> np.ndarray:
        """(J,) this step's σ per joint [m]."""
        sigma = np.full(joints, self.sigma_m)
        source = self.depth_source
        if source is not None:
            depth = np.nan_to_num(np.asarray(source.depth_m, dtype=float))
            sigma = sigma + self.per_m * depth + getattr(source, "pixel_sigma_m", 0.0)
        return sigma

    def __call__(self, t: float, positions: np.ndarray, visible: np.ndarray) -> Observation:
        draw = self.rng.normal(0.0, 1.0, positions.shape)
        if self._state is None or self.rho == 0.0:
            self._state = draw
        else:
            self._state = self.rho * self._state + math.sqrt(1.0 - self.rho ** 2) * draw
        return Observation(positions + self._state * self.sigma(positions.shape[0])[:, None], visible.copy())


class LimbBursts(Stage):
    """Per-limb occlusion bursts: each group of joints is hidden by its own two-state Markov chain.

    With ``b`` = P(hidden → visible) and ``a`` = P(visible → hidden) per step, a burst lasts a geometric
    number of steps with mean ``1 / b`` and the chain is hidden a fraction ``a / (a + b)`` of the time, so::

        b = dt / mean_burst_s,        a = p b / (1 - p)

    give a stationary hidden probability ``p`` and a mean burst of ``mean_burst_s`` seconds. Both must be
    probabilities: ``mean_burst_s >= dt`` and ``p <= 1 / (1 + b)``. Each chain starts in its stationary
    distribution (hidden with probability p) at the first step after :meth:`reset`, then moves once per call.

    Args:
        p: stationary probability that a group is hidden, in [0, 1).
        mean_burst_s: mean length of a hidden burst [s].
        groups: group name → joint indices (e.g. :func:`limb_groups`).
        dt: time between calls [s] (the control period).
    """

    def __init__(self, p: float, mean_burst_s: float, groups: Mapping[str, Sequence[int]], dt: float) -> None:
        super().__init__()
        self.p = _check_probability("LimbBursts", p, below_one=True)
        self.mean_burst_s = _check_positive("LimbBursts: mean_burst_s", mean_burst_s, "[s]")
        self.dt = _check_positive("LimbBursts: dt", dt, "[s]")
        if mean_burst_s < dt:
            raise ValueError(f"LimbBursts: mean_burst_s ({mean_burst_s} s) must be at least dt ({dt} s)")
        if not groups:
            raise ValueError("LimbBursts: groups is empty; expected group name → joint indices")
        self.groups = {name: np.asarray(joints, dtype=int) for name, joints in groups.items()}
        self.p_end = self.dt / self.mean_burst_s  # b
        self.p_start = self.p * self.p_end / (1.0 - self.p)  # a
        if self.p_start > 1.0:
            raise ValueError(f"LimbBursts: p = {p} needs P(visible → hidden) = {self.p_start:.3f} > 1 at "
                             f"mean_burst_s = {mean_burst_s} s, dt = {dt} s; use p <= {1 / (1 + self.p_end):.3f} "
                             "or longer bursts")
        self.hidden: np.ndarray | None = None  # (G,) current state per group, in the order of ``groups``

    def reset(self, rng: np.random.Generator) -> None:
        super().reset(rng)
        self.hidden = None

    def __call__(self, t: float, positions: np.ndarray, visible: np.ndarray) -> Observation:
        u = self.rng.random(len(self.groups))
        if self.hidden is None:
            self.hidden = u < self.p
        else:
            self.hidden = np.where(self.hidden, u >= self.p_end, u < self.p_start)
        visible = visible.copy()
        for joints, hidden in zip(self.groups.values(), self.hidden):
            if hidden:
                visible[joints] = False
        return Observation(positions.copy(), visible)


class Delay(Stage):
    """Delivers the observation of ``delay_s`` ago (rounded to whole steps of ``dt``).

    Until that much history exists, the delivered frame has nothing visible (positions: the current ones).

    Args:
        delay_s: latency [s], >= 0.
        dt: time between calls [s].
    """

    def __init__(self, delay_s: float, dt: float) -> None:
        super().__init__()
        if not (math.isfinite(delay_s) and delay_s >= 0.0):
            raise ValueError(f"Delay: delay_s must be a non-negative number [s], got {delay_s}")
        self.dt = _check_positive("Delay: dt", dt, "[s]")
        self.delay_s = float(delay_s)
        self.steps = int(round(delay_s / dt))
        self._history: deque[Observation] = deque(maxlen=self.steps + 1)

    def reset(self, rng: np.random.Generator) -> None:
        super().reset(rng)
        self._history.clear()

    def __call__(self, t: float, positions: np.ndarray, visible: np.ndarray) -> Observation:
        self._history.append(Observation(positions.copy(), visible.copy()))
        if len(self._history) <= self.steps:
            return Observation(positions.copy(), np.zeros_like(visible))
        oldest = self._history[0]
        return Observation(oldest.positions.copy(), oldest.visible.copy())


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


class Outliers(Stage):
    """Each visible joint is reported ``distance_m`` off in a uniformly random direction with probability ``p``
    per step (a tracker's gross error: a wrong detection, a limb confused with another)."""

    def __init__(self, p: float, distance_m: float) -> None:
        super().__init__()
        self.p = _check_probability("Outliers", p)
        self.distance_m = _check_positive("Outliers: distance_m", distance_m, "[m]")

    def __call__(self, t: float, positions: np.ndarray, visible: np.ndarray) -> Observation:
        joints = positions.shape[0]
        hit = self.rng.random(joints) < self.p
        direction = self.rng.normal(size=(joints, 3))
        direction /= np.maximum(np.linalg.norm(direction, axis=-1, keepdims=True), 1e-12)
        return Observation(positions + (hit[:, None] * self.distance_m) * direction, visible.copy())


class LeftRightSwaps(Stage):
    """With probability ``p`` per step and limb pair (arms, legs), the tracker reports the left limb's joints
    as the right one's and vice versa (positions and visibility exchanged), as body trackers do when a person
    turns or limbs cross.

    Args:
        p: probability per step and pair.
        pairs: pair name → (left joint indices, right joint indices), in matching order (:func:`mirror_pairs`).
    """

    def __init__(self, p: float, pairs: Mapping[str, tuple[Sequence[int], Sequence[int]]]) -> None:
        super().__init__()
        self.p = _check_probability("LeftRightSwaps", p)
        if not pairs:
            raise ValueError("LeftRightSwaps: no left/right limb pairs in this skeleton")
        self.pairs = {name: (np.asarray(a, dtype=int), np.asarray(b, dtype=int)) for name, (a, b) in pairs.items()}

    def __call__(self, t: float, positions: np.ndarray, visible: np.ndarray) -> Observation:
        positions, visible = positions.copy(), visible.copy()
        for (left, right), u in zip(self.pairs.values(), self.rng.random(len(self.pairs))):
            if u < self.p:
                positions[np.r_[left, right]] = positions[np.r_[right, left]]
                visible[np.r_[left, right]] = visible[np.r_[right, left]]
        return Observation(positions, visible)


def mirror_pairs(skeleton: Skeleton) -> dict[str, tuple[tuple[int, ...], tuple[int, ...]]]:
    """Left/right limb pairs by name: "arms" and "legs" → (left joints, right joints) in matching order. A
    joint's mirror is the joint whose name has Left/Right exchanged (or a leading L/R before an upper-case
    letter or an underscore, or a trailing _L/_R before an optional _Site); joints without a mirror are left
    out."""
    names = {n: j for j, n in enumerate(skeleton.joint_names)}
    limbs = skeleton.limb_of_joints()
    pairs: dict[str, tuple[list[int], list[int]]] = {}
    for j, name in enumerate(skeleton.joint_names):
        if limbs[j] not in ("left_arm", "left_leg"):
            continue
        mirror = name.replace("Left", "Right") if "Left" in name else \
            _RIGHT_SUFFIX.sub(r"_R\1", _RIGHT_PREFIX.sub("R", name, count=1), count=1)
        if mirror in names and mirror != name:
            left, right = pairs.setdefault("arms" if limbs[j] == "left_arm" else "legs", ([], []))
            left.append(j)
            right.append(names[mirror])
    return {k: (tuple(a), tuple(b)) for k, (a, b) in pairs.items()}


_RIGHT_PREFIX = re.compile(r"^L(?=[A-Z_])")
_RIGHT_SUFFIX = re.compile(r"_L(_Site)?$")


class OcclusionPipeline:
    """Stages applied in order to the true positions, once per control step.

    Args:
        stages: the observation models, applied first to last.
        seed: seed of the first :meth:`reset`.
    """

    def __init__(self, stages: Sequence[Stage], seed: int | np.random.Generator = 0) -> None:
        bad = [type(s).__name__ for s in stages if not isinstance(s, Stage)]
        if bad:
            raise TypeError(f"OcclusionPipeline: not stages: {', '.join(bad)}; expected Stage instances "
                            "(JointDropout, LimbBursts, LineOfSight, GaussianNoise, Delay, FrameDrops)")
        self.stages = list(stages)
        self.reset(seed)

    def reset(self, seed: int | np.random.Generator) -> None:
        """Clear every stage's state and reseed: one independent Generator per stage from ``seed``.

        Args:
            seed: an integer, or a Generator (e.g. an environment's ``np_random``) that one integer is drawn from.
        """
        if isinstance(seed, np.random.Generator):
            seed = int(seed.integers(2**63 - 1))
        children = np.random.SeedSequence(seed).spawn(len(self.stages))
        for stage, child in zip(self.stages, children):
            stage.reset(np.random.default_rng(child))

    def __call__(self, t: float, positions_true: np.ndarray, visible_in: np.ndarray | None = None) -> Observation:
        """One step.

        Args:
            t: time [s].
            positions_true: (J, 3) true joint positions [m], world frame.
            visible_in: (J,) bool, joints already known hidden (default: all visible).

        Returns:
            Observation: positions (J, 3) [m] with NaN at hidden joints, visible (J,) bool.
        """
        positions = np.array(positions_true, dtype=np.float64)
        if positions.ndim != 2 or positions.shape[1] != 3:
            raise ValueError(f"OcclusionPipeline: positions_true must be (J, 3) [m], got {positions.shape}")
        joints = positions.shape[0]
        visible = np.ones(joints, bool) if visible_in is None else np.array(visible_in, dtype=bool)
        if visible.shape != (joints,):
            raise ValueError(f"OcclusionPipeline: visible_in must be ({joints},) bool, got {visible.shape}")
        observation = Observation(positions, visible)
        for stage in self.stages:
            observation = stage(t, *observation)
        positions = np.where(observation.visible[:, None], observation.positions, np.nan)
        return Observation(positions, observation.visible)
