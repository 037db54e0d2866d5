"""The perception system's configuration (``[perception]``, ``[[perception.camera]]``) and the occlusion
pipeline it builds (:mod:`sim.occlusion`)."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from sim.human_replay import HumanLayout
from sim.occlusion import (
    Camera,
    Cameras,
    Delay,
    FrameDrops,
    GaussianNoise,
    JointDropout,
    LeftRightSwaps,
    LimbBursts,
    LineOfSight,
    NetworkJitter,
    OcclusionPipeline,
    Outliers,
    limb_groups,
    mirror_pairs,
)
from sim.tasks.common import check_ranges
from unimask.config import ConfigError
from unimask.skeleton import Skeleton

__all__ = ["CameraConfig", "PerceptionConfig", "build_perception"]


@dataclass(frozen=True)
class CameraConfig:
    """One ``[[perception.camera]]`` entry (see :class:`sim.occlusion.Camera`).

    Attributes:
        name: its name (``steps.csv`` columns ``seen_by_<name>``); default ``camera<k>``.
        pos: position [m]: in the world, or with ``attach`` in that body's frame.
        target: the point it looks at [m], in the same frame; default with ``attach`` ``pos`` + (0, 0, 0.1):
            along the body's z axis (the Panda hand's approach direction).
        attach: the scene body it is mounted on (e.g. ``"hand"``, the built-in Panda's; ``"robot/hand"`` for a
            robot by MJCF path), or "" (fixed).
        fov_deg: (horizontal, vertical) full field of view [deg], or (0, 0) for no limit.
        range_m: (near, far) [m].
        pixel_noise_px: image-plane noise σ [pixels] (a position noise that grows with depth).
        width_px: image width [pixels] (for ``pixel_noise_px``).
    """

    name: str = ""
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    target: tuple[float, float, float] | None = None
    attach: str = ""
    fov_deg: tuple[float, float] = (0.0, 0.0)
    range_m: tuple[float, float] = (0.0, 1000.0)
    pixel_noise_px: float = 0.0
    width_px: int = 640

    def __post_init__(self) -> None:
        if self.target is None and not self.attach:
            raise ValueError("a fixed camera needs target = [x, y, z] (the point it looks at) [m]")
        if self.target is not None and tuple(self.target) == tuple(self.pos):
            raise ValueError(f"target must differ from pos (the camera looks from pos towards target), both {self.pos}")
        if "+" in self.name:
            raise ValueError(f"name {self.name!r} must not contain '+' (use_cameras joins names with it)")
        limited = self.fov_deg != (0.0, 0.0)
        if limited and not all(0.0 < f < 180.0 for f in self.fov_deg):
            raise ValueError(f"fov_deg must be (horizontal, vertical) in (0, 180) deg, or (0, 0), got {self.fov_deg}")
        if not 0.0 <= self.range_m[0] < self.range_m[1]:
            raise ValueError(f"range_m must be (near, far) with 0 <= near < far [m], got {self.range_m}")
        if self.pixel_noise_px < 0 or (self.pixel_noise_px > 0 and not limited) or self.width_px < 1:
            raise ValueError("pixel_noise_px must be >= 0 and needs fov_deg (and width_px >= 1)")

    def build(self, model: mujoco.MjModel, index: int) -> Camera:
        body = -1
        if self.attach:
            try:
                body = model.body(self.attach).id
            except KeyError:
                names = [model.body(i).name for i in range(model.nbody)]
                listed = ", ".join(n for n in names if n and not n.startswith("human/"))
                raise ConfigError(f"perception.camera[{index}].attach: no body {self.attach!r} in the scene; "
                                  f"bodies: {listed}, and the human's human/<joint name>") from None
        target = self.target if self.target is not None else np.add(self.pos, (0.0, 0.0, 0.1))
        fov = self.fov_deg if self.fov_deg != (0.0, 0.0) else None
        return Camera(self.name or f"camera{index}", self.pos, target, body, fov, self.range_m,
                      self.pixel_noise_px, self.width_px)


@dataclass(frozen=True)
class PerceptionConfig:
    """What the perception system lets through.

    Attributes:
        line_of_sight: hide joints the cameras cannot see for what stands in between (``mj_multiRay``).
        camera: the cameras (``[[perception.camera]]``); none: the scene's fixed "perception" camera, with no
            field-of-view or range limit.
        use_cameras: which of them to use, by name, joined by "+" (e.g. "front+wrist"); "": all. Lets a
            sweep grid compare camera setups declared once.
        self_occlusion: a joint's own limb can hide it (else any hit on its own limb counts as visible).
        self_occlusion_m: a hit on the joint's own limb this far (beyond the joint's radius) before the joint
            still shows it [m]; farther, it hides it.
        burst_p: stationary probability that a limb is hidden (bursty per-limb occlusion) [-].
        burst_s: mean length of a burst [s].
        dropout_p: probability that a joint is hidden in a step, independently [-].
        noise_m: Gaussian position noise σ [m].
        noise_per_m: σ grows by this per metre of distance to the observing camera [m/m].
        noise_correlation_s: the noise's correlation time (first-order autoregressive) [s]; 0: white.
        outlier_p: probability per step that a visible joint is reported ``outlier_m`` off [-].
        outlier_m: how far off an outlier is [m].
        swap_p: probability per step and limb pair (arms, legs) that left and right are swapped [-].
        delay_s: perception (or communication) delay [s].
        frame_drop_p: probability that a whole frame is lost [-].
        jitter_s: mean of the exponential network jitter on top of ``delay_s`` [s] (0: none).
        jitter_buffer_s: the jitter buffer: frames later than this are lost; it adds to the delay [s].
    """

    line_of_sight: bool = True
    camera: tuple[CameraConfig, ...] = ()
    use_cameras: str = ""
    self_occlusion: bool = True
    self_occlusion_m: float = 0.08
    burst_p: float = 0.0
    burst_s: float = 0.4
    dropout_p: float = 0.0
    noise_m: float = 0.0
    noise_per_m: float = 0.0
    noise_correlation_s: float = 0.0
    outlier_p: float = 0.0
    outlier_m: float = 0.3
    swap_p: float = 0.0
    delay_s: float = 0.0
    frame_drop_p: float = 0.0
    jitter_s: float = 0.0
    jitter_buffer_s: float = 0.0

    @property
    def total_delay_s(self) -> float:
        """The delay the predictor's observations arrive with: ``delay_s`` plus the jitter buffer [s]."""
        return self.delay_s + (self.jitter_buffer_s if self.jitter_s > 0 else 0.0)

    def __post_init__(self) -> None:
        check_ranges(self, {"burst_p": (0.0, 0.95, "[-]"), "burst_s": (1e-3, 60.0, "[s]"), "dropout_p": (0.0, 1.0, "[-]"),
                            "noise_m": (0.0, 1.0, "[m]"), "noise_per_m": (0.0, 0.5, "[m/m]"),
                            "self_occlusion_m": (0.0, 0.5, "[m]"),
                            "noise_correlation_s": (0.0, 10.0, "[s]"), "outlier_p": (0.0, 1.0, "[-]"),
                            "outlier_m": (0.01, 5.0, "[m]"), "swap_p": (0.0, 1.0, "[-]"), "delay_s": (0.0, 5.0, "[s]"),
                            "frame_drop_p": (0.0, 1.0, "[-]"), "jitter_s": (0.0, 1.0, "[s]"),
                            "jitter_buffer_s": (0.0, 1.0, "[s]")})
        names = [c.name for c in self.camera if c.name]
        effective = [c.name or f"camera{k}" for k, c in enumerate(self.camera)]  # as build() names them
        if len(set(effective)) != len(effective):  # one name, one steps.csv column: a camera's record would be lost
            raise ValueError(f"camera names must be unique, got {effective} (an unnamed camera k is named camera<k>)")
        unknown = [n for n in self.use_cameras.split("+") if n and n not in names]
        if unknown:
            raise ValueError(f"use_cameras names {', '.join(map(repr, unknown))}, not among the [[perception.camera]] "
                             f"names: {', '.join(names) or 'none'}")
        if self.noise_per_m > 0 and not (self.line_of_sight or self.camera):
            raise ValueError("noise_per_m needs a camera to measure depth from: line_of_sight = true or "
                             "[[perception.camera]] entries")


def build_perception(config: PerceptionConfig, model, data, layout: HumanLayout, skeleton: Skeleton,
                     dt: float, seed: int = 0) -> OcclusionPipeline:
    """The occlusion pipeline of ``config``, stages in a fixed order (cameras and line of sight first: they
    cast rays to the true positions); a stage that is off is left out, so the others draw as before."""
    stages: list = []
    sight = LineOfSight(model, data, layout, model.cam("perception").pos.copy(),
                        self_occlusion=config.self_occlusion, self_margin_m=config.self_occlusion_m) \
        if config.line_of_sight else None
    depth_source = sight
    chosen = set(config.use_cameras.split("+")) - {""}
    cameras = [c.build(model, k) for k, c in enumerate(config.camera) if not chosen or c.name in chosen]
    if cameras:
        depth_source = Cameras(cameras, data, sight)
        stages.append(depth_source)
    elif sight is not None:
        stages.append(sight)
    if config.burst_p > 0:
        stages.append(LimbBursts(config.burst_p, config.burst_s, limb_groups(skeleton), dt))
    if config.dropout_p > 0:
        stages.append(JointDropout(config.dropout_p))
    if config.frame_drop_p > 0:
        stages.append(FrameDrops(config.frame_drop_p))
    if config.jitter_s > 0:
        stages.append(NetworkJitter(config.jitter_s, config.jitter_buffer_s))
    if config.swap_p > 0:
        stages.append(LeftRightSwaps(config.swap_p, mirror_pairs(skeleton)))
    if config.outlier_p > 0:
        stages.append(Outliers(config.outlier_p, config.outlier_m))
    pixel_noise = any(c.pixel_noise_px > 0 for c in config.camera)
    if config.noise_m > 0 or config.noise_per_m > 0 or pixel_noise:
        stages.append(GaussianNoise(config.noise_m, per_m=config.noise_per_m,
                                    depth_source=depth_source if (config.noise_per_m > 0 or pixel_noise) else None,
                                    correlation_s=config.noise_correlation_s, dt=dt))
    if config.total_delay_s > 0:
        stages.append(Delay(config.total_delay_s, dt))
    return OcclusionPipeline(stages, seed=seed)
