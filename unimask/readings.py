"""A tracker's errors on the readings a model is shown in training (``[readings]`` in a training config):
noise and outliers on the visible joints, the clean motion kept as the target."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

__all__ = ["ReadingErrors", "corrupt_readings"]


@dataclass(frozen=True)
class ReadingErrors:
    """A tracker's errors on the joints a model is shown during training (``[readings]`` in a training
    config; all off by default). The loss still compares with the clean motion, so a model trained with them
    learns to forecast the true motion from corrupted readings.

    Attributes:
        noise_m: each window's noise σ is drawn uniformly from [0, noise_m] [m], per coordinate.
        noise_correlation_frames: the noise's correlation time [frames] (first-order autoregressive,
            ρ = exp(-1 / frames)); 0: white.
        outlier_p: probability per frame and joint that a reading is ``outlier_m`` off, in a random direction.
        outlier_m: how far off an outlier is [m].
    """

    noise_m: float = 0.0
    noise_correlation_frames: float = 0.0
    outlier_p: float = 0.0
    outlier_m: float = 0.15

    def __post_init__(self) -> None:
        for name in ("noise_m", "noise_correlation_frames", "outlier_m"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.outlier_p <= 1.0:
            raise ValueError(f"outlier_p must be in [0, 1], got {self.outlier_p}")

    @property
    def active(self) -> bool:
        return self.noise_m > 0 or self.outlier_p > 0


def corrupt_readings(x: torch.Tensor, errors: ReadingErrors, generator: torch.Generator | None = None) -> torch.Tensor:
    """``x`` (B, T, J, 3) [m] with ``errors`` added (a new tensor; ``x`` itself is the clean target)."""
    if not errors.active:
        return x
    batch, frames, joints, _ = x.shape
    out = x.clone()
    if errors.noise_m > 0:
        sigma = torch.rand(batch, 1, 1, 1, generator=generator) * errors.noise_m
        draws = torch.randn(x.shape, generator=generator)
        if errors.noise_correlation_frames > 0:  # AR(1) along time, stationary from the first frame
            rho = math.exp(-1.0 / errors.noise_correlation_frames)
            for t in range(1, frames):
                draws[:, t] = rho * draws[:, t - 1] + math.sqrt(1.0 - rho ** 2) * draws[:, t]
        out = out + sigma.to(x) * draws.to(x)
    if errors.outlier_p > 0:
        hit = torch.rand(batch, frames, joints, 1, generator=generator) < errors.outlier_p
        direction = torch.nn.functional.normalize(torch.randn(x.shape, generator=generator), dim=-1)
        out = out + (hit * errors.outlier_m * direction).to(x)
    return out
