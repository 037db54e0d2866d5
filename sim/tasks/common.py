"""What every task shares: the perception chain (occlusion → predictor) and the open-loop forecast log.

One control step of perception, in the world frame (z up, metres)::

    true joints (J, 3) ──► OcclusionPipeline (seeded) ──► observed (J, 3), NaN where hidden + visible (J,)
                       ──► StreamingPredictor (predicted joints, skeleton y-up frame)
                       ──► Percept: reconstruction ``now`` (P, 3) and forecast ``future`` (H, P, 3)

With a perception delay, the latest observation shows the human ``delay_s`` ago: ``now`` reconstructs that
instant (``Percept.obs_time``) and ``future[k - 1]`` is the estimate ``k`` predictor frames after it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np

from sim.human import R_WORLD_FROM_SKEL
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
    Observation,
    OcclusionPipeline,
    Outliers,
    limb_groups,
    mirror_pairs,
)
from sim.predictors import OnlinePredictor, is_plugin, make_plugin
from unimask.baselines import BASELINES as _ALL_BASELINES
from unimask.config import ConfigError
from unimask.online import StreamingPredictor, shipped_checkpoints
from unimask.skeleton import Skeleton, joint_map

__all__ = [
    "BASELINES",
    "ORACLE",
    "ORACLE_NOW",
    "PREDICTOR_NAMES",
    "OracleTrack",
    "check_ranges",
    "HORIZONS_MS",
    "ForecastLog",
    "Percept",
    "PerceptionConfig",
    "Perceiver",
    "Sensed",
    "perceive_together",
    "build_perception",
    "make_perceiver",
    "make_predictor",
]

# Baselines that run online: those that need no future frames (interpolation does).
BASELINES = tuple(name for name, cls in _ALL_BASELINES.items() if not cls.uses_future)
# The simulation's ground truth as the predictor: the upper bound on what prediction can buy a task.
ORACLE = "oracle"
# The true present pose, its forecast the present held: perfect perception and no prediction. The gap from
# zero-velocity to it is what perception repair can buy; from it to "oracle", what prediction can buy.
ORACLE_NOW = "oracle-now"
ORACLES = (ORACLE, ORACLE_NOW)
PREDICTOR_NAMES = (*BASELINES, *ORACLES)
HORIZONS_MS = (80, 160, 320, 400, 560, 1000)


def check_ranges(config, ranges: dict[str, tuple[float, float, str]]) -> None:
    """Raise ValueError naming the first field of ``config`` outside its range (lo, hi, unit); None = open."""
    for name, (lo, hi, unit) in ranges.items():
        value = getattr(config, name)
        values = value if isinstance(value, tuple) else (value,)
        for v in values:
            if not (np.isfinite(v) and (lo is None or v >= lo) and (hi is None or v <= hi)):
                bounds = f"{'-inf' if lo is None else lo} .. {'inf' if hi is None else hi}"
                raise ValueError(f"{name} must be in {bounds} {unit}, got {value}")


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
        if len(set(names)) != len(names):
            raise ValueError(f"camera names must be unique, got {names}")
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


def make_predictor(name: str, skeleton: Skeleton, t_obs: int = 10, t_pred: int = 25,
                   params: dict | None = None) -> OnlinePredictor:
    """A predictor by name (:mod:`sim.predictors`): a baseline (with its ``params``), a shipped checkpoint, a
    checkpoint file, or a plug-in ("module:Class" or an installed entry point, built with ``params``)."""
    if is_plugin(name):
        return make_plugin(name, params, t_pred=t_pred)
    if name in BASELINES:
        return StreamingPredictor.baseline(name, skeleton.num_predicted, t_obs, t_pred, **(params or {}))
    if name in ORACLES:
        raise ValueError(f"{name!r} is not a streaming predictor: it reads the true motion of a replay, so build "
                         "it with make_perceiver(..., replay=...)")
    if params:
        raise ValueError(f"predictor {name!r} takes no parameters; got {', '.join(params)}")
    try:
        return StreamingPredictor.from_checkpoint(name, skeleton=skeleton)
    except FileNotFoundError:
        raise FileNotFoundError(f"unknown predictor {name!r}; expected one of {', '.join(BASELINES)}, a shipped "
                                f"checkpoint ({', '.join(shipped_checkpoints()) or 'none yet'}) or a file") from None


def make_perceiver(name: str, pipeline: OcclusionPipeline, skeleton: Skeleton, delay_s: float, replay,
                   t_pred: int = 25, params: dict | None = None, aliases: dict[str, str] | None = None) -> Perceiver:
    """The perception chain with the predictor ``name`` on ``skeleton``'s joints; the oracles read the true
    motion from ``replay``. A replay on another tree (a CMU or BVH clip for a Human3.6M predictor) is mapped
    onto ``skeleton`` by :func:`unimask.skeleton.joint_map` with the user's ``aliases`` (a ValueError names
    the joints it cannot map)."""
    same = replay.skeleton.joint_names == skeleton.joint_names
    joints = None if same else joint_map(replay.skeleton, skeleton, aliases)
    if name in ORACLES:
        predicted = np.asarray(skeleton.predicted) if joints is None else joints[list(skeleton.predicted)]
        track = OracleTrack(replay, predicted, t_pred, hold_present=name == ORACLE_NOW)
        return Perceiver(pipeline, None, skeleton, delay_s, oracle=track, joint_map=joints)
    return Perceiver(pipeline, make_predictor(name, skeleton, t_pred=t_pred, params=params), skeleton, delay_s,
                     joint_map=joints)


class OracleTrack:
    """The true motion of the predicted joints, as a perfect reconstruction and forecast.

    Reads every frame of the replayed clip once (world frame) and interpolates linearly between frames;
    times past the clip hold its last frame, as the replay does.

    Args:
        replay: the task's :class:`sim.human_replay.HumanReplay` (its pose is restored to t = 0 afterwards).
        predicted: the skeleton's predicted joint indices.
        t_pred: forecast frames.
        fps: forecast frame rate [Hz].
        hold_present: forecast the present pose held (``oracle-now``) instead of the true future.
    """

    def __init__(self, replay, predicted, t_pred: int = 25, fps: float = 25.0, hold_present: bool = False) -> None:
        self.t_pred, self.fps, self.clip_fps = t_pred, fps, replay.fps
        self.hold_present = hold_present
        track = []
        for i in range(replay.num_frames):
            replay.set_time(i / replay.fps)
            track.append(replay.joint_positions_world()[np.asarray(predicted)])
        replay.set_time(0.0)
        self.track = np.stack(track)  # (T, P, 3)

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(now (P, 3), future (t_pred, P, 3)) at ``t`` [s]: the track at t, t + 1/fps, … (clamped to the clip)."""
        times = t + np.arange(self.t_pred + 1) / self.fps
        frames = np.clip(times * self.clip_fps, 0.0, len(self.track) - 1.0)
        i0 = np.floor(frames).astype(int)
        i1 = np.minimum(i0 + 1, len(self.track) - 1)
        alpha = (frames - i0)[:, None, None]
        poses = (1.0 - alpha) * self.track[i0] + alpha * self.track[i1]
        if self.hold_present:
            return poses[0], np.repeat(poses[:1], self.t_pred, axis=0)
        return poses[0], poses[1:]


class Sensed(NamedTuple):
    """The sensor's half of a control step (:meth:`Perceiver.sense`), before any prediction."""

    t: float  # control time
    truth: np.ndarray  # (J, 3) all joints, true, on the predictor's skeleton
    observation: Observation  # what the sensor reported, NaN where hidden
    seen_by: dict[str, np.ndarray] | None
    occlusion_ms: float


class Percept(NamedTuple):
    """What perception and prediction made of one control step (world frame, metres, seconds), on the
    predictor's skeleton (J joints; the replayed human's joints mapped onto it when its tree differs)."""

    t: float  # control time
    obs_time: float  # the instant the latest observation shows (t - delay)
    truth: np.ndarray  # (J, 3) all joints, true, at t
    observed: np.ndarray  # (J, 3) NaN where hidden
    visible: np.ndarray  # (J,) bool
    now: np.ndarray  # (P, 3) predicted joints at obs_time: as observed where visible, reconstructed elsewhere
    future: np.ndarray  # (H, P, 3) forecast, frame k at obs_time + k / fps
    occlusion_ms: float
    predictor_ms: float
    seen_by: dict[str, np.ndarray] | None = None  # camera name -> (J,) which joints it saw at t (capture time)


class Perceiver:
    """Occlusion pipeline + streaming predictor, with the y-up ↔ z-up rotation in between.

    Args:
        pipeline: the observation models.
        predictor: the streaming predictor (skeleton y-up frame, as trained); None with ``oracle``.
        skeleton: the predictor's skeleton (its ``predicted`` joints are what the predictor sees).
        delay_s: the pipeline's delay [s], so that ``Percept.obs_time`` is right.
        oracle: instead of a predictor, the true motion (``now`` and ``future`` at ``obs_time``).
        joint_map: for each of ``skeleton``'s joints, the index of the replayed human's joint that stands for
            it (:func:`unimask.skeleton.joint_map`), when the human's tree differs; None when it is the same.
            The sensor sees the human's body; what it reports is mapped onto ``skeleton``.
    """

    def __init__(self, pipeline: OcclusionPipeline, predictor: OnlinePredictor | None, skeleton: Skeleton,
                 delay_s: float = 0.0, oracle: OracleTrack | None = None,
                 joint_map: np.ndarray | None = None) -> None:
        if (predictor is None) == (oracle is None):
            raise ValueError("Perceiver needs exactly one of predictor and oracle")
        self.pipeline, self.predictor, self.skeleton, self.oracle = pipeline, predictor, skeleton, oracle
        self.delay_s = delay_s
        # A checkpoint fixes its own forecast rate and length; a plug-in is told the testbed's.
        source = oracle if oracle is not None else predictor
        self.fps, self.t_pred = float(source.fps), int(source.t_pred)
        self.predicted = np.asarray(skeleton.predicted)
        self.joint_map = joint_map
        self.cameras = next((s for s in pipeline.stages if isinstance(s, Cameras)), None)

    def reset(self, seed: int | np.random.Generator) -> None:
        self.pipeline.reset(seed)
        if self.predictor is not None:
            self.predictor.reset(self.skeleton, self.fps, self.t_pred)

    def __call__(self, t: float, truth: np.ndarray) -> Percept:
        """One step from the human's true joints (its own tree's, world frame)."""
        return self.resolve(self.sense(t, truth))

    def sense(self, t: float, truth: np.ndarray) -> Sensed:
        """The sensor's half of a step: the observation models, mapped onto the predictor's skeleton."""
        start = time.perf_counter()
        obs = self.pipeline(t, truth)
        seen = None if self.cameras is None else self.cameras.seen_by
        if self.joint_map is not None:
            m = self.joint_map
            truth, obs = truth[m], Observation(obs.positions[m], obs.visible[m])
            seen = None if seen is None else seen[:, m]
        seen_by = None if seen is None else {c.name: row for c, row in zip(self.cameras.cameras, seen)}
        return Sensed(t, truth, obs, seen_by, (time.perf_counter() - start) * 1e3)

    def reading(self, sensed: Sensed) -> tuple[np.ndarray, np.ndarray]:
        """What the predictor is given: its joints' readings in the skeleton frame (NaN where hidden), and
        which are visible."""
        p = self.predicted
        return sensed.observation.positions[p] @ R_WORLD_FROM_SKEL, sensed.observation.visible[p]

    def resolve(self, sensed: Sensed, prediction: tuple[np.ndarray, np.ndarray, float] | None = None) -> Percept:
        """The predictor's half: the percept of ``sensed``; ``prediction`` (now, future in the skeleton frame,
        its cost [ms]) when it was computed elsewhere (a batched call), else this perceiver's predictor runs."""
        t, obs = sensed.t, sensed.observation
        if self.oracle is not None:
            start = time.perf_counter()
            now, future = self.oracle(t - self.delay_s)
            return Percept(t, t - self.delay_s, sensed.truth, obs.positions, obs.visible, now, future,
                           sensed.occlusion_ms, (time.perf_counter() - start) * 1e3, sensed.seen_by)
        if prediction is None:
            start = time.perf_counter()
            now_skel, future_skel = self.predictor.step(*self.reading(sensed), t)
            prediction = (now_skel, future_skel, (time.perf_counter() - start) * 1e3)
        now_skel, future_skel, predictor_ms = prediction
        # What the sensor saw stays as seen; the predictor fills in only what it did not see.
        p = self.predicted
        seen = obs.visible[p]
        now = np.where(seen[:, None], obs.positions[p], now_skel @ R_WORLD_FROM_SKEL.T)
        return Percept(t, t - self.delay_s, sensed.truth, obs.positions, obs.visible, now,
                       future_skel @ R_WORLD_FROM_SKEL.T, sensed.occlusion_ms, predictor_ms, sensed.seen_by)


def perceive_together(tasks: list) -> list[Percept]:
    """``task.perceive()`` for several tasks stepped together, with one batched predictor call when their
    predictors are alike streaming predictors (the same checkpoint or baseline); the percepts equal those
    of separate calls up to the batched arithmetic's rounding."""
    sensed = [task.sense() for task in tasks]
    streams = [task.perceiver.predictor for task in tasks]
    if len(tasks) > 1 and all(isinstance(s, StreamingPredictor) for s in streams):
        for task, stream, s in zip(tasks, streams, sensed):
            stream.observe(*task.perceiver.reading(s), s.t)
        predictions = StreamingPredictor.predict_many(streams)
        percepts = [task.perceiver.resolve(s, (p.now, p.future, p.latency_ms))
                    for task, s, p in zip(tasks, sensed, predictions)]
    else:
        percepts = [task.perceiver.resolve(s) for task, s in zip(tasks, sensed)]
    for task, percept in zip(tasks, percepts):
        task.accept(percept)
    return percepts


class ForecastLog:
    """Open-loop prediction error against the simulation's ground truth, gathered step by step.

    Each step stores the truth of the predicted joints and the percept; :meth:`summary` scores, after the
    episode, the reconstruction against the truth at ``obs_time`` and each forecast frame against the
    truth at ``obs_time + k / fps`` (the nearest control step; frames past the episode's end are skipped).
    """

    def __init__(self, predicted: np.ndarray, control_hz: float, fps: float) -> None:
        self.predicted, self.control_hz, self.fps = np.asarray(predicted), control_hz, fps
        self._truth: list[np.ndarray] = []
        self._entries: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []

    def add(self, percept: Percept) -> None:
        self._truth.append(percept.truth[self.predicted])
        self._entries.append((percept.obs_time, percept.visible[self.predicted], percept.now, percept.future))

    def _step_of(self, time_s: float) -> int:
        return int(round(time_s * self.control_hz))

    def per_step_reconstruction_mm(self) -> list[float]:
        """Reconstruction error of each step [mm] (NaN while the delay's first frames are empty)."""
        out = []
        for obs_time, _, now, _ in self._entries:
            i = self._step_of(obs_time)
            out.append(float("nan") if i < 0 else 1e3 * float(np.linalg.norm(now - self._truth[i], axis=-1).mean()))
        return out

    def per_step_forecast_mm(self, horizon_ms: int) -> list[float]:
        """Forecast error of each step at one horizon [mm] (NaN where the truth is not known)."""
        k = int(round(horizon_ms * self.fps / 1000.0))
        out = []
        for obs_time, _, _, future in self._entries:
            j = self._step_of(obs_time + k / self.fps)
            ok = obs_time >= 0 and 1 <= k <= len(future) and j < len(self._truth)
            out.append(1e3 * float(np.linalg.norm(future[k - 1] - self._truth[j], axis=-1).mean()) if ok else float("nan"))
        return out

    def summary(self, horizons_ms: tuple[int, ...] = HORIZONS_MS) -> dict:
        """{"reconstruction_mm", "reconstruction_hidden_mm", "forecast_mm": {horizon: MPJPE}, "forecast_held_mm":
        the same for the reconstruction of now held (what no forecast would have scored)} (means)."""
        steps = len(self._truth)
        all_err, hidden_err = [], []
        forecast: dict[int, list[float]] = {h: [] for h in horizons_ms}
        held: dict[int, list[float]] = {h: [] for h in horizons_ms}  # the same reconstruction, not forecast
        for obs_time, visible, now, future in self._entries:
            i = self._step_of(obs_time)
            if i < 0:
                continue
            err = np.linalg.norm(now - self._truth[i], axis=-1)
            all_err.append(err.mean())
            if (~visible).any():
                hidden_err.extend(err[~visible])
            for h in horizons_ms:
                k = int(round(h * self.fps / 1000.0))
                j = self._step_of(obs_time + k / self.fps)
                if 1 <= k <= len(future) and j < steps:
                    forecast[h].append(np.linalg.norm(future[k - 1] - self._truth[j], axis=-1).mean())
                    held[h].append(np.linalg.norm(now - self._truth[j], axis=-1).mean())
        return {
            "reconstruction_mm": _mean_mm(all_err),
            "reconstruction_hidden_mm": _mean_mm(hidden_err),
            "forecast_mm": {str(h): _mean_mm(v) for h, v in forecast.items()},
            "forecast_held_mm": {str(h): _mean_mm(v) for h, v in held.items()},
        }


def _mean_mm(values: list[float]) -> float | None:
    return round(1e3 * float(np.mean(values)), 3) if len(values) else None
