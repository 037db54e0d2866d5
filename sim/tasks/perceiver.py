"""The perception chain of a control step: the sensor (the occlusion pipeline), then the predictor.

One control step of perception, in the world frame (z up, metres)::

    true joints (J, 3) ──► OcclusionPipeline (seeded) ──► observed (J, 3), NaN where hidden + visible (J,)
                       ──► StreamingPredictor (predicted joints, skeleton y-up frame)
                       ──► Percept: reconstruction ``now`` (P, 3) and forecast ``future`` (H, P, 3)

With a perception delay, the latest observation shows the human ``delay_s`` ago: ``now`` reconstructs that
instant (``Percept.obs_time``) and ``future[k - 1]`` is the estimate ``k`` predictor frames after it.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from sim.human import R_WORLD_FROM_SKEL
from sim.occlusion import Cameras, Observation, OcclusionPipeline
from sim.predictors import OnlinePredictor, is_plugin, make_plugin
from sim.tasks.common import BASELINES, ORACLE_NOW, ORACLES
from unimask.export import OnnxPredictor
from unimask.online import (
    ModelPredictor,
    StreamingPredictor,
    load_predictor,
    resolve_checkpoint,
    shipped_checkpoints,
)
from unimask.skeleton import Skeleton, joint_map

__all__ = ["OracleTrack", "Percept", "Perceiver", "Sensed", "make_perceiver", "make_predictor", "perceive_together"]


def make_predictor(name: str, skeleton: Skeleton, t_obs: int = 10, t_pred: int = 25,
                   params: dict | None = None, runtime: str = "torch") -> OnlinePredictor:
    """A predictor by name (:mod:`sim.predictors`): a baseline (with its ``params``), a shipped checkpoint, a
    checkpoint file, or a plug-in ("module:Class" or an installed entry point, built with ``params``).
    A checkpoint's network runs on ``runtime`` ("torch" or "onnxruntime", :mod:`unimask.export`); the other
    predictors ignore it."""
    if is_plugin(name):
        return make_plugin(name, params, t_pred=t_pred)
    if name in BASELINES:
        return StreamingPredictor.baseline(name, skeleton.num_predicted, t_obs, t_pred, **(params or {}))
    if name in ORACLES:
        raise ValueError(f"{name!r} is not a streaming predictor: it reads the true motion of a replay, so build "
                         "it with make_perceiver(..., replay=...)")
    spread = bool((params or {}).get("spread"))
    if params and set(params) != {"spread"}:
        raise ValueError(f"predictor {name!r} takes no parameters but spread = true; got {', '.join(params)}")
    try:
        return _streaming_checkpoint(name, skeleton, runtime, spread)
    except FileNotFoundError:
        raise FileNotFoundError(f"unknown predictor {name!r}; expected one of {', '.join(BASELINES)}, a shipped "
                                f"checkpoint ({', '.join(shipped_checkpoints()) or 'none yet'}) or a file") from None


def _streaming_checkpoint(name: str, skeleton: Skeleton, runtime: str = "torch",
                          spread: bool = False) -> StreamingPredictor:
    """A streaming predictor on a checkpoint (or an ONNX model: always on ONNX Runtime), its model read once
    per process: every episode (a Gymnasium env's reset, a vector env's copies) builds its own stream around
    the same read-only model in eval mode, instead of reading and building it again (80 ms of the 300 ms a
    handover task took to build). ``spread``: the forecast is the mean of the checkpoint's calibrated
    hypotheses, with their spread (:mod:`unimask.hypotheses`)."""
    path = resolve_checkpoint(name).resolve()
    stat = path.stat()  # a rewritten file has another mtime or size, and is read again
    key = (str(path), stat.st_mtime_ns, stat.st_size, skeleton.name, skeleton.joint_names, tuple(skeleton.parents),
           skeleton.offsets.tobytes(), tuple(skeleton.predicted), runtime)
    if key not in _MODELS:
        if len(_MODELS) >= 8:
            _MODELS.pop(next(iter(_MODELS)))
        _MODELS[key] = (OnnxPredictor(path).check_use("world", skeleton) if path.suffix == ".onnx"
                        else load_predictor(path, skeleton=skeleton, frame="world", runtime=runtime))
    if spread:
        from unimask.hypotheses import from_checkpoint

        return StreamingPredictor.from_predictor(from_checkpoint(_MODELS[key]))
    return StreamingPredictor.from_predictor(_MODELS[key])


_MODELS: dict[tuple, ModelPredictor] = {}  # checkpoints' predictors read in this process (at most 8, oldest dropped)


def make_perceiver(name: str, pipeline: OcclusionPipeline, skeleton: Skeleton, delay_s: float, replay,
                   t_pred: int = 25, params: dict | None = None, aliases: dict[str, str] | None = None,
                   runtime: str = "torch") -> Perceiver:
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
    predictor = make_predictor(name, skeleton, t_pred=t_pred, params=params, runtime=runtime)
    return Perceiver(pipeline, predictor, skeleton, delay_s, joint_map=joints)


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
        self.t_pred, self.fps, self.predicted = t_pred, fps, np.asarray(predicted)
        self.hold_present = hold_present
        self.read(replay)

    def read(self, replay) -> None:
        """Read the replay's clip (again, after :meth:`sim.human_replay.HumanReplay.set_clip`)."""
        self.clip_fps = replay.fps
        track = []
        for i in range(replay.num_frames):
            replay.set_time(i / replay.fps)
            track.append(replay.joint_positions_world()[self.predicted])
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
    future_std: np.ndarray | None = None  # (H, P, 3) the forecast's standard deviation per axis [m], if given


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

    def follow_clip(self, replay) -> None:
        """After the replay's clip was swapped (:meth:`sim.human_replay.HumanReplay.set_clip`): the oracle
        reads the new clip; a predictor only sees what the sensor reports, so it needs nothing."""
        if self.oracle is not None:
            self.oracle.read(replay)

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

    def resolve(self, sensed: Sensed, prediction: tuple | None = None) -> Percept:
        """The predictor's half: the percept of ``sensed``; ``prediction`` (now, future in the skeleton frame,
        its cost [ms], its spread or None) when it was computed elsewhere (a batched call), else this
        perceiver's predictor runs (and its optional ``spread()`` is read)."""
        t, obs = sensed.t, sensed.observation
        if self.oracle is not None:
            start = time.perf_counter()
            now, future = self.oracle(t - self.delay_s)
            return Percept(t, t - self.delay_s, sensed.truth, obs.positions, obs.visible, now, future,
                           sensed.occlusion_ms, (time.perf_counter() - start) * 1e3, sensed.seen_by)
        if prediction is None:
            start = time.perf_counter()
            now_skel, future_skel = self.predictor.step(*self.reading(sensed), t)
            prediction = (now_skel, future_skel, (time.perf_counter() - start) * 1e3, predictor_spread(self.predictor))
        now_skel, future_skel, predictor_ms, spread = prediction
        # What the sensor saw stays as seen; the predictor fills in only what it did not see.
        p = self.predicted
        seen = obs.visible[p]
        now = np.where(seen[:, None], obs.positions[p], now_skel @ R_WORLD_FROM_SKEL.T)
        # The frames differ by a permutation of the axes, so each axis's deviation is carried as it is.
        std = None if spread is None else spread @ np.abs(R_WORLD_FROM_SKEL.T)
        return Percept(t, t - self.delay_s, sensed.truth, obs.positions, obs.visible, now,
                       future_skel @ R_WORLD_FROM_SKEL.T, sensed.occlusion_ms, predictor_ms, sensed.seen_by, std)


def predictor_spread(predictor) -> np.ndarray | None:
    """The optional spread of the predictor's last forecast ((t_pred, P, 3) std [m], skeleton frame), or None."""
    spread = getattr(predictor, "spread", None)
    return spread() if callable(spread) else None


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
        percepts = [task.perceiver.resolve(s, (p.now, p.future, p.latency_ms, stream.spread()))
                    for task, s, p, stream in zip(tasks, sensed, predictions, streams)]
    else:
        percepts = [task.perceiver.resolve(s) for task, s in zip(tasks, sensed)]
    for task, percept in zip(tasks, percepts):
        task.accept(percept)
    return percepts
