"""A predictor of your own in the loop: a constant-acceleration extrapolator.

Run it in any scenario (from the repository root):

    PYTHONPATH=docs/examples unimask-sim run scenarios/handover.toml \
        --set 'predictor.name="custom_predictor:Predictor"'

or put ``name = "custom_predictor:Predictor"`` (and ``params = { window = 8 }``) under ``[predictor]``.
The protocol is two methods (sim.predictors): ``reset(skeleton, fps, t_pred)`` once per episode and
``step(positions, visible, t) -> (now, future)`` once per control step. Positions are metres in the
skeleton frame (y up), NaN where a joint is hidden.
"""

import numpy as np


class Predictor:
    """Fit a parabola in time (position, velocity, acceleration) per joint by least squares to its visible
    readings among the last ``window`` steps, and extrapolate it. A joint seen fewer than three times in
    the window gets a line, once a point; a joint not seen in the window holds its last reading.

    Args:
        window: how many control steps of readings to fit (more: smoother under noise, slower to react).
        damping: scales the fitted acceleration (0: constant velocity).
    """

    def __init__(self, window: int = 8, damping: float = 0.5) -> None:
        if window < 3:
            raise ValueError(f"window must be >= 3 steps, got {window}")
        self.window, self.damping = window, damping

    def reset(self, skeleton, fps: float, t_pred: int) -> None:
        joints = skeleton.num_predicted
        self.horizon = np.arange(1, t_pred + 1) / fps  # [s] after the latest reading
        self.times = np.zeros(self.window)
        self.points = np.zeros((self.window, joints, 3))
        self.seen = np.zeros((self.window, joints), bool)
        self.last = np.zeros((joints, 3))  # every joint's last reading, however old

    def step(self, positions: np.ndarray, visible: np.ndarray, t: float):
        seen = visible & np.isfinite(positions).all(-1)
        for buffer in (self.times, self.points, self.seen):
            buffer[:] = np.roll(buffer, -1, axis=0)
        self.times[-1], self.seen[-1] = t, seen
        self.points[-1] = np.where(seen[:, None], positions, 0.0)
        self.last[seen] = positions[seen]
        now = self.last.copy()
        future = np.repeat(now[None], len(self.horizon), axis=0)
        for j in np.flatnonzero(self.seen.any(axis=0)):
            coefficients = self._fit(self.times[self.seen[:, j]] - t, self.points[self.seen[:, j], j])
            now[j] = coefficients[0]
            future[:, j] = self._at(coefficients, self.horizon)
        return now, future

    def _fit(self, lags: np.ndarray, points: np.ndarray) -> np.ndarray:
        """(3, 3) the parabola c0 + c1 τ + c2 τ² through readings at lags τ <= 0 [s] (c2 damped)."""
        degree = min(len(lags), 3) - 1
        basis = np.stack([lags**k for k in range(degree + 1)], axis=1)
        solution = np.linalg.lstsq(basis, points, rcond=None)[0]
        coefficients = np.zeros((3, 3))
        coefficients[: degree + 1] = solution
        coefficients[2] *= self.damping
        return coefficients

    @staticmethod
    def _at(coefficients: np.ndarray, lead: np.ndarray) -> np.ndarray:
        return coefficients[0] + lead[:, None] * coefficients[1] + lead[:, None] ** 2 * coefficients[2]
