"""A body tracker's errors on the positions it reports: :class:`GaussianNoise`, :class:`Outliers` and
:class:`LeftRightSwaps` (with :func:`mirror_pairs`)."""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence

import numpy as np

from sim.occlusion.stages import Observation, Stage, _check_positive, _check_probability
from unimask.skeleton import Skeleton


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
