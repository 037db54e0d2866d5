"""The one protocol every predictor in the loop follows, and how a scenario's ``predictor.name`` becomes one.

A predictor is any object with two methods (:class:`OnlinePredictor`)::

    reset(skeleton, fps, t_pred)          # once per episode, before the first step
    step(positions, visible, t) -> (now, future)   # once per control step

- ``skeleton``: the :class:`unimask.skeleton.Skeleton` it predicts; the joints it sees and returns are
  ``skeleton.predicted`` (P of them, in that order; names ``skeleton.joint_names[j]``).
- ``positions``: (P, 3) the latest reading of those joints [m], in the skeleton frame (y up, as the
  datasets are); NaN where the joint is hidden. ``visible``: (P,) bool, False where hidden.
- ``t``: the control time [s]; it increases by one control period per call.
- ``now``: (P, 3) the pose at the latest reading, every joint (the testbed keeps what was seen as seen and
  uses ``now`` only where it was not). ``future``: (t_pred, P, 3), frame k at ``k / fps`` seconds after it.

Optional, confidence: ``spread() -> (t_pred, P, 3) or None``, read after each ``step``: the forecast's standard
deviation per frame, joint and axis [m] (a Gaussian per axis; the built-in Kalman filter gives its filter's).
The testbed scores its calibration (coverage of the 50 % and 90 % intervals, CRPS) beside the error, and
passes it on in ``Percept.future_std`` (world frame) to the policy.

The built-ins follow it too: :class:`unimask.online.StreamingPredictor` (the baselines and every
checkpoint). A scenario names a predictor by

- a baseline name (``zero-velocity``, ``kalman``, ...), a shipped checkpoint name or a checkpoint file;
- ``"package.module:ClassName"``: a class importable from ``sys.path`` (``PYTHONPATH``), constructed with
  ``[predictor] params`` as keyword arguments;
- the name of an entry point in the group ``unimask_sim.predictors`` of an installed package
  (``[project.entry-points."unimask_sim.predictors"] my-model = "my_pkg.model:Predictor"``).
"""

from __future__ import annotations

import inspect
from importlib.metadata import entry_points
from typing import Any, Protocol, runtime_checkable

import numpy as np

from sim.plugins import CLASS_PATH, call_plugin, load_class
from unimask.skeleton import Skeleton

__all__ = ["ENTRY_POINT_GROUP", "OnlinePredictor", "PredictorError", "CheckedPredictor", "installed_predictors",
           "check_plugin_params", "is_plugin", "load_plugin_class", "make_plugin"]

ENTRY_POINT_GROUP = "unimask_sim.predictors"
PROTOCOL = "reset(skeleton, fps, t_pred) and step(positions, visible, t) -> (now, future)"


@runtime_checkable
class OnlinePredictor(Protocol):
    def reset(self, skeleton: Skeleton, fps: float, t_pred: int) -> None: ...

    def step(self, positions: np.ndarray, visible: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]: ...


class PredictorError(ValueError):
    """A plug-in predictor that cannot be used; the message names it and what is wrong."""


def installed_predictors() -> dict[str, str]:
    """Entry-point name -> "module:attr" for every predictor an installed package registers."""
    return {ep.name: ep.value for ep in entry_points(group=ENTRY_POINT_GROUP)}


def is_plugin(name: str) -> bool:
    """Whether ``name`` names a plug-in (an entry point or "module:Class") rather than a built-in."""
    return bool(CLASS_PATH.match(name)) or name in installed_predictors()


def load_plugin_class(name: str) -> type:
    """The class that ``name`` ("module:Class" or an entry point's name) refers to, checked against the
    protocol; PredictorError names what is missing."""
    installed = installed_predictors()
    key = f"predictor {name!r} (an entry point)" if name in installed else "predictor"
    return load_class(installed.get(name, name), key, ("reset", "step"), PROTOCOL, PredictorError)


def check_plugin_params(name: str, params: dict[str, Any]) -> None:
    """Raise PredictorError when ``params`` do not fit the plug-in class's constructor (nothing is built)."""
    cls = load_plugin_class(name)
    try:
        inspect.signature(cls).bind(**params)
    except TypeError as exc:
        raise PredictorError(f"predictor {name!r}: params {sorted(params)} do not fit "
                             f"{cls.__qualname__}{inspect.signature(cls)} ({exc})") from None


def make_plugin(name: str, params: dict[str, Any] | None = None, fps: float = 25.0,
                t_pred: int = 25) -> CheckedPredictor:
    """Build the plug-in ``name`` with ``params`` as keyword arguments, wrapped so that its outputs are checked;
    it will forecast ``t_pred`` frames at ``fps``."""
    params = params or {}
    check_plugin_params(name, params)
    return CheckedPredictor(load_plugin_class(name)(**params), name, fps, t_pred)


class CheckedPredictor:
    """A plug-in predictor whose every output is checked for shape and finiteness, and whose exceptions are
    caught, so that a wrong return value or a failure is an error naming the predictor and the step, where
    it leaves the plug-in, and not a crash somewhere downstream."""

    def __init__(self, predictor: OnlinePredictor, name: str, fps: float = 25.0, t_pred: int = 25) -> None:
        self.predictor, self.name, self.fps, self.t_pred = predictor, name, fps, t_pred
        self._joints, self._steps, self._t = 0, 0, float("nan")

    def reset(self, skeleton: Skeleton, fps: float, t_pred: int) -> None:
        self._joints, self._steps = skeleton.num_predicted, 0
        call_plugin(self._label, "reset()", lambda: self.predictor.reset(skeleton, fps, t_pred),
                    "before the episode's first step", PredictorError)

    def step(self, positions: np.ndarray, visible: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        self._steps, self._t = self._steps + 1, t
        result = call_plugin(self._label, "step()", lambda: self.predictor.step(positions, visible, t), self._when,
                             PredictorError)
        if not (isinstance(result, tuple) and len(result) == 2):
            raise PredictorError(f"{self._label}: step() returned {type(result).__name__} {self._when}, expected "
                                 "a tuple (now, future)")
        joints, t_pred = self._joints, self.t_pred
        try:
            now, future = (np.asarray(a, dtype=np.float64) for a in result)
        except (TypeError, ValueError) as exc:
            raise PredictorError(f"{self._label}: step() returned values that are not arrays of numbers "
                                 f"{self._when} ({exc})") from None
        for label, array, shape in (("now", now, (joints, 3)), ("future", future, (t_pred, joints, 3))):
            if array.shape != shape:
                raise PredictorError(f"{self._label}: step() returned {label} of shape {array.shape} {self._when}, "
                                     f"expected {shape}")
            if not np.isfinite(array).all():
                kind = "NaN" if np.isnan(array).any() else "inf"
                what = "its forecast (future)" if label == "future" else "its present pose (now)"
                raise PredictorError(f"{self._label} returned {kind} in {what} {self._when}")
        return now, future

    @property
    def _label(self) -> str:
        return f"predictor {self.name!r}"

    @property
    def _when(self) -> str:
        return f"at step {self._steps} (t = {self._t:.3f} s)"

    def spread(self) -> np.ndarray | None:
        """The plug-in's optional ``spread()`` after a step: (t_pred, P, 3) standard deviations [m], finite and
        >= 0, or None."""
        method = getattr(self.predictor, "spread", None)
        if not callable(method):
            return None
        spread = call_plugin(self._label, "spread()", method, self._when, PredictorError)
        if spread is None:
            return None
        spread = np.asarray(spread, dtype=np.float64)
        if spread.shape != (self.t_pred, self._joints, 3) or not np.isfinite(spread).all() or (spread < 0).any():
            raise PredictorError(f"{self._label}: spread() at t = {self._t:.3f} s returned {spread.shape} at step "
                                 f"{self._steps}; expected ({self.t_pred}, {self._joints}, 3) finite standard "
                                 "deviations >= 0 [m], or None")
        return spread
