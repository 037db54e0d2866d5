"""A spread for a world-frame model's forecast: several hypotheses of one window, and their calibration.

The world-frame checkpoints are trained on every heading (``random_yaw``), so the same window turned about
the vertical and the forecast turned back is an equally valid answer. Where the network is sure, the
``hypotheses`` turned copies agree; where the motion is ambiguous (will the walking hand turn in or pass?)
they part. Their mean is the forecast and their standard deviation per frame, joint and axis, times a
per-frame ``scale`` fitted on held-out takes (:func:`fit_scale`: the scale that minimises the CRPS there), the
spread. One batched call of the network per window: the cost is the network at batch ``hypotheses``.

The scale is stored in the checkpoint (``meta["spread"]``, written by ``unimask calibrate``:
:mod:`unimask.calibrate`), with the hypothesis count and the takes it was fitted on.
"""

from __future__ import annotations

import math

import numpy as np
import torch

__all__ = ["HypothesesPredictor", "calibration", "fit_scale", "from_checkpoint", "gaussian_crps"]

SCALE_GRID = np.exp(np.linspace(np.log(0.1), np.log(100.0), 121))  # candidate scales, 6 % apart


def _yaw_matrices(count: int, dtype: torch.dtype) -> torch.Tensor:
    """(count, 3, 3) rotations about the skeleton's vertical (y) by evenly spaced angles, the first 0."""
    angles = torch.arange(count, dtype=torch.float64) * (2 * math.pi / count)
    c, s = torch.cos(angles), torch.sin(angles)
    zero, one = torch.zeros_like(c), torch.ones_like(c)
    rows = [torch.stack([c, zero, s], -1), torch.stack([zero, one, zero], -1), torch.stack([-s, zero, c], -1)]
    return torch.stack(rows, -2).to(dtype)


class HypothesesPredictor:
    """``predictor`` (a world-frame window predictor: (x, visible) → every frame, positions relative to the
    window's origin) asked ``hypotheses`` times, the window turned about the vertical each time.

    Args:
        predictor: the model (e.g. :class:`unimask.model_predictor.ModelPredictor`).
        hypotheses: turned copies, at least 2.
        scale: (T,) or scalar factor on the standard deviation per frame (1 = the raw spread).
    """

    uses_future = True

    def __init__(self, predictor, hypotheses: int = 8, scale: np.ndarray | float = 1.0) -> None:
        if not (isinstance(hypotheses, int) and 2 <= hypotheses <= 64):
            raise ValueError(f"hypotheses must be a whole number in 2 .. 64, got {hypotheses!r}")
        self.predictor, self.hypotheses = predictor, hypotheses
        self.scale = torch.as_tensor(np.asarray(scale, dtype=np.float64))
        self.name = f"{getattr(predictor, 'name', 'model')}+{hypotheses} hypotheses"
        for key in ("meta", "window", "checkpoint_name"):
            if hasattr(predictor, key):
                setattr(self, key, getattr(predictor, key))

    def __call__(self, x: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
        return self.with_spread(x, visible)[0]

    @torch.inference_mode()
    def with_spread(self, x: torch.Tensor, visible: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean, standard deviation), both (B, T, J, 3): over the turned hypotheses, the deviation scaled."""
        B, T = x.shape[:2]
        rot = _yaw_matrices(self.hypotheses, x.dtype)  # (K, 3, 3)
        turned = torch.einsum("kij,btnj->kbtni", rot, x).reshape(self.hypotheses * B, *x.shape[1:])
        out = self.predictor(turned, visible.repeat(self.hypotheses, 1, 1))
        back = torch.einsum("kji,kbtnj->kbtni", rot, out.reshape(self.hypotheses, B, *out.shape[1:]))
        scale = self.scale.to(x.dtype)
        if scale.ndim:
            scale = scale[:T].view(1, T, 1, 1)
        return back.mean(0), back.std(0) * scale


def gaussian_crps(error: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """CRPS of a Gaussian N(0, sigma^2) forecast of ``error`` (truth minus mean), elementwise [units of error];
    sigma 0 gives |error|."""
    from scipy.stats import norm

    sigma = np.asarray(sigma, dtype=float)
    error = np.abs(np.asarray(error, dtype=float))
    safe = np.maximum(sigma, 1e-12)
    z = error / safe
    crps = safe * (z * (2 * norm.cdf(z) - 1) + 2 * norm.pdf(z) - 1 / np.sqrt(np.pi))
    return np.where(sigma > 0, crps, error)


def calibration(error: np.ndarray, sigma: np.ndarray) -> dict[str, float]:
    """How a Gaussian spread ``sigma`` covers ``error`` (truth minus mean), over all entries: the shares inside
    the central 50 % and 90 % intervals (calibrated: 0.5 and 0.9) and the mean CRPS [units of error]."""
    from scipy.stats import norm

    z = np.abs(error) / np.maximum(sigma, 1e-12)
    return {"coverage50": float((z <= norm.ppf(0.75)).mean()), "coverage90": float((z <= norm.ppf(0.95)).mean()),
            "crps": float(gaussian_crps(error, sigma).mean())}


def fit_scale(error: np.ndarray, raw_sigma: np.ndarray) -> np.ndarray:
    """Per frame, the factor on ``raw_sigma`` that minimises the mean CRPS of ``error``; both (N, T, ...)."""
    T = error.shape[1]
    e, s = error.reshape(error.shape[0], T, -1), raw_sigma.reshape(raw_sigma.shape[0], T, -1)
    scales = np.ones(T)
    for t in range(T):
        if not s[:, t].any():  # an observed frame: no spread to scale
            continue
        crps = [gaussian_crps(e[:, t], k * s[:, t]).mean() for k in SCALE_GRID]
        scales[t] = SCALE_GRID[int(np.argmin(crps))]
    return scales


def from_checkpoint(predictor) -> HypothesesPredictor:
    """A loaded checkpoint's predictor with its calibrated spread (``meta["spread"]``, ``unimask calibrate``).

    Raises:
        ValueError: the checkpoint carries no calibrated spread.
    """
    record = predictor.meta.get("spread")
    if not record:
        raise ValueError(f"{predictor.meta['path']}: checkpoint has no calibrated spread; write one with "
                         "`unimask calibrate CHECKPOINT --root DIR --out FILE`")
    return HypothesesPredictor(predictor, int(record["hypotheses"]), np.asarray(record["scale"]))
