"""Predictors built on trained checkpoints, and the streaming predictor of the testbed.

Reading a checkpoint and building its model is :func:`unimask.checkpoints.load_checkpoint` (re-exported here);
using it where its skeleton, frame or window differ is an error that says what differs.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from unimask.baselines import Predictor
from unimask.checkpoints import SHIPPED_DIR, CheckpointError, load_checkpoint, resolve_checkpoint, shipped_checkpoints
from unimask.export import OnnxPredictor, cached_onnx
from unimask.hypotheses import HypothesesPredictor
from unimask.model import UniMaskM
from unimask.model_predictor import ModelPredictor
from unimask.skeleton import Skeleton

__all__ = ["CheckpointError", "SHIPPED_DIR", "shipped_checkpoints", "resolve_checkpoint", "load_checkpoint",
           "ModelPredictor", "load_predictor", "Prediction", "StreamingPredictor"]


def load_predictor(path_or_name: str | Path, *, frame: str | None = None, skeleton: Skeleton | None = None,
                   device: str = "cpu", runtime: str = "torch") -> ModelPredictor:
    """A checkpoint as a predictor; ``runtime="onnxruntime"`` runs its network with ONNX Runtime
    (:mod:`unimask.export`; exported once, then cached)."""
    model, meta = load_checkpoint(path_or_name, skeleton=skeleton, frame=frame, device=device)
    if runtime == "torch":
        return ModelPredictor(model, meta)
    if runtime == "onnxruntime" and device == "cpu":
        return OnnxPredictor(cached_onnx(model, meta))
    raise ValueError(f"runtime must be 'torch', or 'onnxruntime' on the CPU; got {runtime!r} on {device!r}")


class Prediction(NamedTuple):
    """Output of one streaming step.

    Attributes:
        now: (J, 3) reconstruction of the latest observed frame (occluded joints filled) [m].
        future: (H, J, 3) forecast of the next H frames [m].
        latency_ms: wall time of this ``predict`` call [ms].

    The forecast's spread, when the predictor gives one, is :meth:`StreamingPredictor.spread`.
    """

    now: np.ndarray
    future: np.ndarray
    latency_ms: float


def _predictor_key(predictor) -> tuple:
    """What makes two predictors interchangeable in one batched call: the checkpoint, or the baseline and
    its parameters."""
    if isinstance(predictor, ModelPredictor):
        return ("model", type(predictor).__name__, str(predictor.meta.get("path")))
    if isinstance(predictor, HypothesesPredictor):
        return ("hypotheses", predictor.hypotheses, _predictor_key(predictor.predictor), predictor.scale.tolist())
    return (type(predictor).__name__, tuple(sorted((k, repr(v)) for k, v in vars(predictor).items())))


class StreamingPredictor:
    """Observed poses and visibility masks in a ring buffer → reconstruction of now + forecast.

    Copes with fewer frames than the window at start-up (the first frame is repeated backwards, hidden) and
    with wholly hidden frames (filled from the neighbours the buffer holds). A joint hidden for longer than
    the window keeps its last reading, carried with the body: its offset from the reference joint when last
    seen is entered as seen at the window's latest reading of the reference joint (when the reference is
    not in the window either, the absolute reading at the oldest frame). Without it, a long occlusion
    burst left the limb with no information at all, and the filled window put it at the reference joint. Positions are in the world
    frame; for the network they are taken relative to the reference joint's position in the latest frame
    (filled if it is occluded), as in training.
    """

    def __init__(self, predictor: Predictor, num_joints: int, t_obs: int = 10, t_pred: int = 25,
                 reference_joint: int = 0, fps: float = 25.0) -> None:
        self.predictor = predictor
        self.num_joints, self.t_obs, self.t_pred, self.fps = num_joints, t_obs, t_pred, fps
        self.reference_joint = reference_joint
        self._poses = np.zeros((t_obs, num_joints, 3))
        self._visible = np.zeros((t_obs, num_joints), bool)
        self._count = 0
        self._last_t = -np.inf
        self._last_seen = np.zeros((num_joints, 3))
        self._ever_seen = np.zeros(num_joints, bool)
        self._last_offset = np.zeros((num_joints, 3))  # from the reference joint, when both were seen
        self._offset_known = np.zeros(num_joints, bool)
        self.latencies_ms: list[float] = []
        self._spread: np.ndarray | None = None

    @classmethod
    def from_model(cls, model: UniMaskM, t_obs: int = 10, t_pred: int = 25, frame: str = "world") -> StreamingPredictor:
        meta = {"window": t_obs + t_pred, "path": "in-memory"}
        return cls(ModelPredictor(model, meta), model.skeleton.num_predicted, t_obs, t_pred,
                   model.skeleton.reference_position())

    @classmethod
    def from_checkpoint(cls, path_or_name: str | Path, skeleton: Skeleton | None = None) -> StreamingPredictor:
        return cls.from_loaded(*load_checkpoint(path_or_name, skeleton=skeleton, frame="world"))

    @classmethod
    def from_loaded(cls, model: UniMaskM, meta: dict) -> StreamingPredictor:
        """A stream of its own around an already loaded checkpoint (``load_checkpoint``'s model and meta),
        which several streams may share: the model is only read."""
        return cls.from_predictor(ModelPredictor(model, meta))

    @classmethod
    def from_predictor(cls, predictor: ModelPredictor) -> StreamingPredictor:
        """A stream of its own around a checkpoint's predictor (:func:`load_predictor`), which several
        streams may share."""
        meta = predictor.meta
        return cls(predictor, meta["skeleton"].num_predicted, int(meta["t_obs"]), int(meta["t_pred"]),
                   meta["skeleton"].reference_position(), float(meta["fps"]))

    @classmethod
    def baseline(cls, name: str, num_joints: int, t_obs: int = 10, t_pred: int = 25, **params) -> StreamingPredictor:
        from unimask.baselines import make_baseline

        return cls(make_baseline(name, **params), num_joints, t_obs, t_pred)

    def reset(self, skeleton: Skeleton | None = None, fps: float | None = None, t_pred: int | None = None) -> None:
        """Forget every frame. With the testbed's arguments (the predictor protocol of :mod:`sim.predictors`)
        it checks that they are what this predictor was built for."""
        asked = {"joints": None if skeleton is None else skeleton.num_predicted, "fps": fps, "t_pred": t_pred}
        own = {"joints": self.num_joints, "fps": self.fps, "t_pred": self.t_pred}
        wrong = [f"{k} {asked[k]} (built for {own[k]})" for k in own if asked[k] is not None and asked[k] != own[k]]
        if wrong:
            raise ValueError(f"StreamingPredictor.reset: {', '.join(wrong)}")
        self._count, self._last_t = 0, -np.inf
        self._visible[:] = False
        self._ever_seen[:] = False
        self._offset_known[:] = False

    def observe(self, positions: np.ndarray, mask: np.ndarray, t: float) -> None:
        """Add one frame: positions (J, 3) [m] (hidden entries may hold anything, even NaN), mask (J,)
        True = visible, t [s] (finite, must increase).

        Raises:
            ValueError: wrong shapes, values that are not numbers, or a time that is not finite or does not
                increase; the predictor's state is then unchanged.
        """
        try:
            positions = np.asarray(positions, dtype=np.float64)
            mask = np.asarray(mask, dtype=bool)
            t = float(t)
        except (TypeError, ValueError) as err:
            raise ValueError(f"observe: positions, mask and t must be numbers ({err})") from None
        if positions.shape != (self.num_joints, 3) or mask.shape != (self.num_joints,):
            raise ValueError(f"observe: expected positions ({self.num_joints}, 3) and mask ({self.num_joints},), "
                             f"got {positions.shape} and {mask.shape}")
        if not math.isfinite(t):  # NaN would compare false with every later time and end the order check
            raise ValueError(f"observe: time {t} s is not finite; expected a finite time [s]")
        if t <= self._last_t:
            raise ValueError(f"observe: time {t} s does not increase (last {self._last_t} s)")
        mask = mask & np.isfinite(positions).all(-1)  # a NaN reading is a hidden joint
        self._poses = np.roll(self._poses, -1, axis=0)
        self._visible = np.roll(self._visible, -1, axis=0)
        self._poses[-1] = np.where(mask[:, None], positions, 0.0)
        self._visible[-1] = mask
        self._last_seen[mask] = positions[mask]
        self._ever_seen |= mask
        if mask[self.reference_joint]:
            self._last_offset[mask] = positions[mask] - positions[self.reference_joint]
            self._offset_known |= mask
        self._count += 1
        self._last_t = t

    def step(self, positions: np.ndarray, mask: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        """observe() then predict(): (now (J, 3), future (t_pred, J, 3)), the predictor protocol's call."""
        self.observe(positions, mask, t)
        now, future, _ = self.predict()
        return now, future

    def predict(self) -> Prediction:
        """Reconstruction of the latest frame and the forecast of the next ``t_pred`` frames."""
        return StreamingPredictor.predict_many([self])[0]

    @staticmethod
    def predict_many(streams: list[StreamingPredictor]) -> list[Prediction]:
        """:meth:`predict` of several streams with one call of the first one's predictor on the stacked
        windows (for environments stepped together). The streams must share the predictor kind and window:
        the same checkpoint (or baseline) with the same frame counts."""
        if not streams:
            return []
        first = streams[0]
        for stream in streams[1:]:
            if (stream.t_obs, stream.t_pred, stream.num_joints) != (first.t_obs, first.t_pred, first.num_joints) \
                    or _predictor_key(stream.predictor) != _predictor_key(first.predictor):
                raise ValueError("predict_many: the streams differ in predictor or window; batch only alike ones")
        start = time.perf_counter()
        windows = [stream._window() for stream in streams]
        x, vis, origin = (torch.cat(parts) for parts in zip(*windows))
        if hasattr(first.predictor, "with_spread"):
            mean, std = first.predictor.with_spread(x - origin, vis)
            out, spreads = (mean + origin).numpy(), std.numpy()
        else:
            out, spreads = (first.predictor(x - origin, vis) + origin).numpy(), [None] * len(streams)
        latency = (time.perf_counter() - start) * 1000.0 / len(streams)
        predictions = []
        for stream, frames, spread in zip(streams, out, spreads):
            stream.latencies_ms.append(latency)
            stream._spread = None if spread is None else spread[stream.t_obs:]
            predictions.append(Prediction(frames[stream.t_obs - 1], frames[stream.t_obs:], latency))
        return predictions

    def spread(self) -> np.ndarray | None:
        """The last forecast's standard deviation per frame, joint and axis, (t_pred, J, 3) [m], from a window
        predictor with ``with_spread(x, visible) -> (mean, std)`` (the Kalman filter); None when the predictor
        gives none (the optional half of the predictor protocol, :mod:`sim.predictors`)."""
        return self._spread

    def _window(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The network's input for now: (1, T, J, 3) poses, (1, T, J) visibility, (1, 1, 1, 3) origin."""
        if self._count == 0:
            raise RuntimeError("predict() before any observe()")
        poses, visible = self._poses.copy(), self._visible.copy()
        missing = self.t_obs - min(self._count, self.t_obs)
        if missing:  # start-up: too few frames yet; the missing ones are hidden
            visible[:missing] = False
        self._carry_stale(poses, visible)
        origin = torch.from_numpy(self._reference_origin(poses, visible)).view(1, 1, 1, 3)
        window = self.t_obs + self.t_pred
        x = torch.zeros(1, window, self.num_joints, 3, dtype=torch.float64)
        x[0, : self.t_obs] = torch.from_numpy(poses)
        vis = torch.zeros(1, window, self.num_joints, dtype=torch.bool)
        vis[0, : self.t_obs] = torch.from_numpy(visible)
        return x, vis, origin

    def _carry_stale(self, poses: np.ndarray, visible: np.ndarray) -> None:
        """Enter joints hidden for the whole window at their last reading (see the class docstring)."""
        stale = self._ever_seen & ~visible.any(axis=0)
        if not stale.any():
            return
        ref_seen = np.flatnonzero(visible[:, self.reference_joint])
        carried = stale & self._offset_known if len(ref_seen) else np.zeros_like(stale)
        if carried.any():
            f = ref_seen[-1]
            poses[f, carried] = poses[f, self.reference_joint] + self._last_offset[carried]
            visible[f, carried] = True
        absolute = stale & ~carried
        poses[0, absolute], visible[0, absolute] = self._last_seen[absolute], True

    def _reference_origin(self, poses: np.ndarray, visible: np.ndarray) -> np.ndarray:
        """Latest visible reading of the reference joint (what filling would give at the last frame);
        zero when it was never seen in the buffer."""
        seen = np.flatnonzero(visible[:, self.reference_joint])
        return poses[seen[-1], self.reference_joint].copy() if len(seen) else np.zeros(3)
