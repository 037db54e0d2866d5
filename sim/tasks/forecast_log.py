"""The open-loop forecast error of an episode, scored against the simulation's ground truth."""

from __future__ import annotations

import numpy as np

from sim.tasks.common import HORIZONS_MS
from sim.tasks.perceiver import Percept
from unimask.hypotheses import gaussian_crps

__all__ = ["ForecastLog"]


class ForecastLog:
    """Open-loop prediction error against the simulation's ground truth, gathered step by step.

    Each step stores the truth of the predicted joints and the percept; :meth:`summary` scores, after the
    episode, the reconstruction against the truth at ``obs_time`` and each forecast frame against the
    truth at ``obs_time + k / fps`` (the nearest control step; frames past the episode's end are skipped).
    """

    def __init__(self, predicted: np.ndarray, control_hz: float, fps: float, hand: int | None = None) -> None:
        """``hand``: the row (of the predicted joints) of the hand the task depends on; the summary then also
        scores that joint alone (``hand_forecast_mm``, ``hand_reconstruction_mm``)."""
        self.predicted, self.control_hz, self.fps = np.asarray(predicted), control_hz, fps
        self.hand = hand
        self._spreads: list[np.ndarray | None] = []
        self._truth: list[np.ndarray] = []
        self._entries: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []

    def add(self, percept: Percept) -> None:
        self._truth.append(percept.truth[self.predicted])
        self._entries.append((percept.obs_time, percept.visible[self.predicted], percept.now, percept.future))
        self._spreads.append(percept.future_std)

    def _step_of(self, time_s: float) -> int:
        return int(round(time_s * self.control_hz))

    def _scored_frame(self, obs_time: float, horizon_ms: int, future: np.ndarray) -> tuple[int, int] | None:
        """(forecast frame k, the control step whose truth it is scored against) at ``horizon_ms`` after
        ``obs_time``, or None when the forecast is shorter or the episode ended before it."""
        k = int(round(horizon_ms * self.fps / 1000.0))
        j = self._step_of(obs_time + k / self.fps)
        return (k, j) if 1 <= k <= len(future) and j < len(self._truth) else None

    def per_step_reconstruction_mm(self) -> list[float]:
        """Reconstruction error of each step [mm] (NaN while the delay's first frames are empty)."""
        out = []
        for obs_time, _, now, _ in self._entries:
            i = self._step_of(obs_time)
            out.append(float("nan") if i < 0 else 1e3 * float(np.linalg.norm(now - self._truth[i], axis=-1).mean()))
        return out

    def per_step_forecast_mm(self, horizon_ms: int) -> list[float]:
        """Forecast error of each step at one horizon [mm] (NaN where the truth is not known)."""
        out = []
        for obs_time, _, _, future in self._entries:
            scored = self._scored_frame(obs_time, horizon_ms, future) if obs_time >= 0 else None
            if scored is None:
                out.append(float("nan"))
                continue
            k, j = scored
            out.append(1e3 * float(np.linalg.norm(future[k - 1] - self._truth[j], axis=-1).mean()))
        return out

    def summary(self, horizons_ms: tuple[int, ...] = HORIZONS_MS) -> dict:
        """{"reconstruction_mm", "reconstruction_hidden_mm", "forecast_mm": {horizon: MPJPE}, "forecast_held_mm":
        the same for the reconstruction of now held (what no forecast would have scored)} (means)."""
        all_err, hidden_err, hand_now = [], [], []
        forecast: dict[int, list[float]] = {h: [] for h in horizons_ms}
        held: dict[int, list[float]] = {h: [] for h in horizons_ms}  # the same reconstruction, not forecast
        hand: dict[int, list[float]] = {h: [] for h in horizons_ms}
        for obs_time, visible, now, future in self._entries:
            i = self._step_of(obs_time)
            if i < 0:
                continue
            err = np.linalg.norm(now - self._truth[i], axis=-1)
            all_err.append(err.mean())
            if self.hand is not None:
                hand_now.append(err[self.hand])
            if (~visible).any():
                hidden_err.extend(err[~visible])
            for h in horizons_ms:
                if (scored := self._scored_frame(obs_time, h, future)) is not None:
                    k, j = scored
                    errors = np.linalg.norm(future[k - 1] - self._truth[j], axis=-1)
                    forecast[h].append(errors.mean())
                    held[h].append(np.linalg.norm(now - self._truth[j], axis=-1).mean())
                    if self.hand is not None:
                        hand[h].append(errors[self.hand])
        result = {
            "reconstruction_mm": _mean_mm(all_err),
            "reconstruction_hidden_mm": _mean_mm(hidden_err),
            "forecast_mm": {str(h): _mean_mm(v) for h, v in forecast.items()},
            "forecast_held_mm": {str(h): _mean_mm(v) for h, v in held.items()},
        }
        if self.hand is not None:
            result["hand_reconstruction_mm"] = _mean_mm(hand_now)
            result["hand_forecast_mm"] = {str(h): _mean_mm(v) for h, v in hand.items()}
        if self._spreads and all(s is not None for s in self._spreads):
            result.update(self._calibration(horizons_ms))
        return result

    def _calibration(self, horizons_ms: tuple[int, ...]) -> dict:
        """How well the forecast's spread (a Gaussian per axis) covers the truth, per horizon: the share of
        joint axes inside the central 50 % and 90 % intervals (``coverage50``/``coverage90``, calibrated: 0.5 and
        0.9) and the mean CRPS per axis [mm] (a proper score: lower is better, and equals the absolute error for
        a spread of zero)."""
        from scipy.stats import norm

        z50, z90 = norm.ppf(0.75), norm.ppf(0.95)
        scores: dict[int, list[np.ndarray]] = {h: [] for h in horizons_ms}
        for (obs_time, _, _, future), spread in zip(self._entries, self._spreads):
            for h in horizons_ms:
                if obs_time >= 0 and (scored := self._scored_frame(obs_time, h, future)) is not None:
                    k, j = scored
                    scores[h].append(np.stack([future[k - 1] - self._truth[j], spread[k - 1]]).reshape(2, -1))
        out: dict[str, dict[str, float | None]] = {"coverage50": {}, "coverage90": {}, "crps_mm": {}}
        for h, parts in scores.items():
            if not parts:
                out["coverage50"][str(h)] = out["coverage90"][str(h)] = out["crps_mm"][str(h)] = None
                continue
            error, sigma = np.concatenate(parts, axis=1)
            z = np.abs(error) / np.maximum(sigma, 1e-9)
            out["coverage50"][str(h)] = round(float((z <= z50).mean()), 4)
            out["coverage90"][str(h)] = round(float((z <= z90).mean()), 4)
            out["crps_mm"][str(h)] = round(1e3 * float(gaussian_crps(error, sigma).mean()), 3)
        return out


def _mean_mm(values: list[float]) -> float | None:
    return round(1e3 * float(np.mean(values)), 3) if len(values) else None
