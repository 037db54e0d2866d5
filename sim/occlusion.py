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
  in :data:`sim.human.VISUAL_GEOM_GROUP` (3) never occlude. Put it first: it casts rays to the positions it
  receives.
- :class:`GaussianNoise` (sigma_m), :class:`Delay` (delay_s, dt), :class:`FrameDrops` (p),
  :class:`NetworkJitter` (jitter_s, buffer_s): frames that arrive too late for the jitter buffer.

Example::

    pipeline = OcclusionPipeline([LineOfSight(model, data, layout, camera_pos_world),
                                  LimbBursts(0.1, 0.5, limb_groups(skeleton), dt=0.04),
                                  GaussianNoise(0.01), Delay(0.08, dt=0.04)], seed=3)
    observed_pos, visible = pipeline(t, replay.joint_positions_world())
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import mujoco
import numpy as np

from sim.human import VISUAL_GEOM_GROUP, HumanLayout
from unimask.skeleton import Skeleton

__all__ = [
    "OCCLUDING_GEOM_GROUPS",
    "Delay",
    "FrameDrops",
    "GaussianNoise",
    "JointDropout",
    "LimbBursts",
    "LineOfSight",
    "NetworkJitter",
    "Observation",
    "OcclusionPipeline",
    "Stage",
    "limb_groups",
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
    """Adds independent N(0, sigma_m²) noise [m] to every coordinate."""

    def __init__(self, sigma_m: float) -> None:
        super().__init__()
        if not (math.isfinite(sigma_m) and sigma_m >= 0.0):
            raise ValueError(f"GaussianNoise: sigma_m must be a non-negative number [m], got {sigma_m}")
        self.sigma_m = float(sigma_m)

    def __call__(self, t: float, positions: np.ndarray, visible: np.ndarray) -> Observation:
        noise = self.rng.normal(0.0, 1.0, positions.shape) * self.sigma_m
        return Observation(positions + noise, visible.copy())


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
    """A joint is visible only if the ray from the camera to it meets nothing but flesh of its own limb.

    One ``mujoco.mj_multiRay`` call per step casts a ray from the camera to every joint (static geoms
    included, no body excluded, groups filtered by ``geomgroup``: by default all but the visual-only group 3).
    A ray stops at its first hit; the joint is visible if there is no hit, if the hit geom belongs to the
    joint's own limb group, or if the hit lies at least ``joint distance - joint radius - margin_m`` from the
    camera (the joint sits inside its own capsules, :attr:`HumanLayout.joint_radius`). Anything else in
    front — robot, scene objects, other limbs — hides it. Geoms with alpha 0 are invisible to MuJoCo's rays.

    Reads the current ``data`` (run ``mj_kinematics`` first; :meth:`HumanReplay.set_time` does).

    Args:
        model, data: the compiled scene with the human.
        layout: the human in that model (:meth:`HumanLayout.from_model`).
        camera_pos_world: (3,) camera position [m]; settable later through the attribute.
        geomgroup: include flag per geom group (``mjNGROUP`` values of 0 or 1).
        margin_m: extra tolerance on the joint's depth inside its flesh [m].
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, layout: HumanLayout,
                 camera_pos_world: np.ndarray | Sequence[float], *,
                 geomgroup: Sequence[int] = OCCLUDING_GEOM_GROUPS, margin_m: float = 0.01) -> None:
        super().__init__()
        if len(geomgroup) != mujoco.mjNGROUP or any(g not in (0, 1) for g in geomgroup):
            raise ValueError(f"LineOfSight: geomgroup must be {mujoco.mjNGROUP} flags of 0 or 1, got {geomgroup}")
        self.model, self.data, self.layout = model, data, layout
        self.camera_pos_world = np.asarray(camera_pos_world, dtype=np.float64)
        if self.camera_pos_world.shape != (3,):
            raise ValueError(f"LineOfSight: camera_pos_world must be (3,) [m], got {self.camera_pos_world.shape}")
        self.geomgroup = np.asarray(geomgroup, dtype=np.uint8)
        self.margin_m = float(margin_m)
        joints = layout.skeleton.num_joints
        self._geom_id = np.zeros(joints, dtype=np.int32)
        self._dist = np.zeros(joints)

    def reset(self, rng: np.random.Generator) -> None:
        super().reset(rng)  # deterministic: the generator is never used

    def visible_from_camera(self, positions_world: np.ndarray) -> np.ndarray:
        """(J,) bool: which of the points (J, 3) [m] the camera sees, by the rule in the class docstring."""
        delta = np.asarray(positions_world, dtype=np.float64) - self.camera_pos_world
        distance = np.linalg.norm(delta, axis=-1)
        direction = delta / np.maximum(distance, 1e-12)[:, None]  # unit rays: hit distances come back in [m]
        mujoco.mj_multiRay(self.model, self.data, self.camera_pos_world, direction.reshape(-1), self.geomgroup,
                           True, -1, self._geom_id, self._dist, None, len(distance), mujoco.mjMAXVAL)
        no_hit = self._geom_id < 0
        hit_limb = np.where(no_hit, -1, self.layout.geom_limb[np.maximum(self._geom_id, 0)])
        own_limb = hit_limb == self.layout.joint_limb
        in_flesh = self._dist >= distance - self.layout.joint_radius - self.margin_m
        return no_hit | own_limb | in_flesh

    def __call__(self, t: float, positions: np.ndarray, visible: np.ndarray) -> Observation:
        return Observation(positions.copy(), visible & self.visible_from_camera(positions))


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
