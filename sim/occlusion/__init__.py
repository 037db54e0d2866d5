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

Modules: :mod:`sim.occlusion.stages` (the :class:`Stage` interface and the random stages),
:mod:`sim.occlusion.tracker_errors` (noise, outliers, swaps), :mod:`sim.occlusion.line_of_sight` (line of
sight and cameras), :mod:`sim.occlusion.pipeline` (:class:`OcclusionPipeline`); every name is importable
from :mod:`sim.occlusion`.

Example::

    pipeline = OcclusionPipeline([LineOfSight(model, data, layout, camera_pos_world),
                                  LimbBursts(0.1, 0.5, limb_groups(skeleton), dt=0.04),
                                  GaussianNoise(0.01), Delay(0.08, dt=0.04)], seed=3)
    observed_pos, visible = pipeline(t, replay.joint_positions_world())
"""

from __future__ import annotations

from sim.occlusion.line_of_sight import OCCLUDING_GEOM_GROUPS, Camera, Cameras, LineOfSight
from sim.occlusion.pipeline import OcclusionPipeline
from sim.occlusion.stages import (
    Delay,
    FrameDrops,
    JointDropout,
    LimbBursts,
    NetworkJitter,
    Observation,
    Stage,
    limb_groups,
)
from sim.occlusion.tracker_errors import GaussianNoise, LeftRightSwaps, Outliers, mirror_pairs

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
