"""Baseline predictors: zero-velocity, constant velocity, interpolation.

Every predictor shares one call: ``predictor(x, visible) -> x_hat`` with x (B, T, J, C), visible (B, T, J)
bool (True = visible, the convention of :mod:`unimask.masks`) and x_hat (B, T, J, C) for every frame.

Extrapolating baselines (zero-velocity, constant velocity) use only the observed past: they have
``uses_future = False``, and the evaluation hides every frame after the observed ones before calling them,
so a revealed future token or an inbetweening keyframe never reaches them. Occlusion holes in the past are
filled by interpolation (or the last visible value) before they extrapolate, as the occluded-input
protocol prescribes.
"""

from __future__ import annotations

from typing import Protocol

import torch

from unimask.fill import fill_missing

__all__ = ["Predictor", "ZeroVelocity", "ConstantVelocity", "Interpolation", "BASELINES", "make_baseline"]


class Predictor(Protocol):
    name: str

    def __call__(self, x: torch.Tensor, visible: torch.Tensor) -> torch.Tensor: ...


class ZeroVelocity:
    """Repeat the last observed pose (the filled past, repeated)."""

    name = "zero-velocity"
    uses_future = False

    def __call__(self, x: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
        return fill_missing(x, visible)


class ConstantVelocity:
    """Extrapolate the velocity between the last two observed frames."""

    name = "constant-velocity"
    uses_future = False

    def __call__(self, x: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
        filled = fill_missing(x, visible)
        frames = torch.arange(x.shape[1], device=x.device)
        seen = visible.any(-1)  # (B, T)
        last = torch.where(seen, frames, -1).amax(-1).clamp(min=0)  # (B,) last observed frame
        prev = (last - 1).clamp(min=0)
        batch = torch.arange(x.shape[0], device=x.device)
        velocity = filled[batch, last] - filled[batch, prev]  # (B, J, C)
        steps = (frames[None, :] - last[:, None]).clamp(min=0)  # (B, T)
        return filled + steps[..., None, None].to(x.dtype) * velocity[:, None]


class Interpolation:
    """Linear interpolation between visible values (inbetweening); repeat-last after the final one."""

    name = "interpolation"
    uses_future = True

    def __call__(self, x: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
        return fill_missing(x, visible)


BASELINES = {cls.name: cls for cls in (ZeroVelocity, ConstantVelocity, Interpolation)}


def make_baseline(name: str) -> Predictor:
    if name not in BASELINES:
        raise ValueError(f"unknown baseline {name!r}; expected one of {', '.join(BASELINES)}")
    return BASELINES[name]()
