"""The :class:`OcclusionPipeline`: stages applied in order once per control step, one seeded Generator per stage."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sim.occlusion.stages import Observation, Stage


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
