"""The stage interface (:class:`Stage`, :class:`Observation`), the argument checks the stages share, and the
random stages that hide joints or whole frames: :class:`JointDropout`, :class:`FrameDrops`,
:class:`NetworkJitter`, :class:`LimbBursts` (with :func:`limb_groups`) and :class:`Delay`."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np

from unimask.skeleton import Skeleton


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
