"""Baseline predictors: zero-velocity, constant velocity, least-squares velocity, Kalman, interpolation.

Every predictor shares one call: ``predictor(x, visible) -> x_hat`` with x (B, T, J, C), visible (B, T, J)
bool (True = visible, the convention of :mod:`unimask.masks`) and x_hat (B, T, J, C) for every frame.

Extrapolating baselines (zero-velocity, constant velocity) use only the observed past: they have
``uses_future = False``, and the evaluation hides every frame after the observed ones before calling them,
so a revealed future token or an inbetweening keyframe never reaches them. Occlusion holes in the past are
filled by interpolation (or the last visible value) before they extrapolate, as the occluded-input
protocol prescribes. The least-squares and Kalman baselines read only the visible entries, so a hole
costs them information but never a made-up reading.

Their defaults (``LsqVelocity.window``, ``Kalman.accel_std`` / ``noise_std``) were tuned once on training
motions (``docs/tools/tune_baselines.py``, Human3.6M S1 with the testbed's 5 mm noise; docs/results.md).
"""

from __future__ import annotations

from typing import Protocol

import torch

from unimask.fill import fill_missing

__all__ = ["Predictor", "ZeroVelocity", "ConstantVelocity", "LsqVelocity", "Kalman", "Interpolation", "BASELINES",
           "make_baseline"]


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


def _last_observed_frame(visible: torch.Tensor) -> torch.Tensor:
    """(B,) index of the last frame with any visible joint (0 when none)."""
    frames = torch.arange(visible.shape[1], device=visible.device)
    return torch.where(visible.any(-1), frames, -1).amax(-1).clamp(min=0)


def _after_last_visible(visible: torch.Tensor) -> torch.Tensor:
    """(B, T, J) True at frames after each joint's last visible frame (what an extrapolator must predict)."""
    frames = torch.arange(visible.shape[1], device=visible.device).view(1, -1, 1)
    last = torch.where(visible, frames, -1).amax(1, keepdim=True)  # (B, 1, J)
    return frames > last


class LsqVelocity:
    """Fit a straight line (position + velocity) per joint and axis by least squares to the visible readings
    of the last ``window`` observed frames, and extrapolate it.

    Averaging over several frames is what makes it hold up under sensor noise, where the two-frame
    difference of :class:`ConstantVelocity` amplifies it. A joint with fewer than two visible readings in
    the window keeps its last visible value (zero velocity).

    Args:
        window: frames of the fit, counted back from the last observed frame (>= 2).
    """

    name = "lsq-velocity"
    uses_future = False

    def __init__(self, window: int = 6) -> None:
        if not isinstance(window, int) or window < 2:
            raise ValueError(f"window must be an integer >= 2, got {window!r}")
        self.window = window

    def __call__(self, x: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
        filled = fill_missing(x, visible)
        frames = torch.arange(x.shape[1], device=x.device, dtype=x.dtype)
        last = _last_observed_frame(visible).to(x.dtype)  # (B,)
        tau = frames[None, :] - last[:, None]  # (B, T) time relative to the last observed frame [frames]
        in_window = (tau <= 0) & (tau > -self.window)
        w = (visible & in_window[..., None]).to(x.dtype)  # (B, T, J)
        tau3 = tau[..., None]
        s0, s1, s2 = w.sum(1), (w * tau3).sum(1), (w * tau3**2).sum(1)  # (B, J)
        xs = torch.where(visible[..., None], x, 0.0)
        sx, stx = (w[..., None] * xs).sum(1), (w * tau3)[..., None].mul(xs).sum(1)  # (B, J, C)
        det = s0 * s2 - s1**2
        ok = (det > 1e-9)[..., None]
        slope = torch.where(ok, (s0[..., None] * stx - s1[..., None] * sx) / det.clamp(min=1e-9)[..., None], 0.0)
        intercept = torch.where(ok, (sx - slope * s1[..., None]) / s0.clamp(min=1e-9)[..., None],
                                filled[torch.arange(x.shape[0]), last.long()])
        line = intercept[:, None] + tau[..., None, None] * slope[:, None]  # (B, T, J, C)
        return torch.where(_after_last_visible(visible)[..., None], line, filled)


class Kalman:
    """Per-joint, per-axis constant-velocity Kalman filter over the observed window, then its prediction.

    State (position, velocity) with discrete white-noise acceleration (σ = ``accel_std``), readings of the
    position with noise σ = ``noise_std``. A hidden joint is a missing reading: the filter predicts and skips
    the update, so its uncertainty grows instead of a filled-in value being believed. Each joint starts at
    its first visible reading with zero velocity (σ 1 m/s). The forecast is the state propagated forward.

    The filter is a few lines of batched torch over all joints at once: a library filter (filterpy, last
    released 2018) would run one Python object per joint and axis, 66 per call.

    Args:
        accel_std: process noise, white acceleration σ [m/s²].
        noise_std: reading noise σ [m].
        fps: frame rate of the window [Hz].
    """

    name = "kalman"
    uses_future = False

    def __init__(self, accel_std: float = 1.0, noise_std: float = 0.005, fps: float = 25.0) -> None:
        for key, value in (("accel_std", accel_std), ("noise_std", noise_std), ("fps", fps)):
            if not (isinstance(value, (int, float)) and value > 0):
                raise ValueError(f"{key} must be a number > 0, got {value!r}")
        self.accel_std, self.noise_std, self.dt = float(accel_std), float(noise_std), 1.0 / fps

    def __call__(self, x: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
        return self.with_spread(x, visible)[0]

    def with_spread(self, x: torch.Tensor, visible: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(estimate, its standard deviation [m]), both (B, T, J, C): the filter's position variance at every
        frame, which grows through hidden frames and the forecast (0 where a reading is kept as seen; 1 m
        for a joint never seen)."""
        B, T, J, C = x.shape
        dt, r = self.dt, self.noise_std**2
        q = self.accel_std**2 * torch.tensor([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]], dtype=x.dtype)
        F = torch.tensor([[1.0, dt], [0.0, 1.0]], dtype=x.dtype)
        last = int(_last_observed_frame(visible).max())
        z = torch.where(visible[..., None], x, 0.0).permute(0, 2, 3, 1).reshape(-1, T)  # (N, T) readings
        seen = visible[..., None].expand(B, T, J, C).permute(0, 2, 3, 1).reshape(-1, T)
        state = torch.zeros(z.shape[0], 2, dtype=x.dtype)
        cov = torch.diag(torch.tensor([r, 1.0], dtype=x.dtype)).expand(z.shape[0], 2, 2).clone()
        started = torch.zeros(z.shape[0], dtype=torch.bool)
        estimates = torch.zeros(z.shape[0], T, dtype=x.dtype)
        variances = torch.zeros(z.shape[0], T, dtype=x.dtype)
        for t in range(T):
            if t > 0:  # predict (joints not yet seen stay at their prior)
                state = torch.where(started[:, None], state @ F.T, state)
                cov = torch.where(started[:, None, None], F @ cov @ F.T + q, cov)
            if t <= last:
                first = seen[:, t] & ~started
                state[first, 0] = z[first, t]
                started |= first
                update = seen[:, t] & ~first
                gain = cov[:, :, 0] / (cov[:, 0, 0] + r)[:, None]  # (N, 2)
                innovation = torch.where(update, z[:, t] - state[:, 0], 0.0)
                state = state + gain * innovation[:, None]
                cov = torch.where(update[:, None, None], cov - gain[:, :, None] * cov[:, None, 0, :], cov)
            estimates[:, t] = state[:, 0]
            variances[:, t] = cov[:, 0, 0]
        out = estimates.reshape(B, J, C, T).permute(0, 3, 1, 2)
        std = variances.clamp(min=0.0).sqrt().reshape(B, J, C, T).permute(0, 3, 1, 2)
        never = ~visible.any(1)  # (B, J): nothing to filter; same as fill_missing (zeros)
        out = torch.where(never[:, None, :, None], 0.0, out)
        std = torch.where(never[:, None, :, None], 1.0, std)
        return torch.where(visible[..., None], x, out), torch.where(visible[..., None], 0.0, std)


class Interpolation:
    """Linear interpolation between visible values (inbetweening); repeat-last after the final one."""

    name = "interpolation"
    uses_future = True

    def __call__(self, x: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
        return fill_missing(x, visible)


BASELINES = {cls.name: cls for cls in (ZeroVelocity, ConstantVelocity, LsqVelocity, Kalman, Interpolation)}


def make_baseline(name: str, **params) -> Predictor:
    """A baseline by name; ``params`` are its constructor's arguments (an unknown one is a ValueError)."""
    if name not in BASELINES:
        raise ValueError(f"unknown baseline {name!r}; expected one of {', '.join(BASELINES)}")
    try:
        return BASELINES[name](**params)
    except TypeError:
        import inspect

        allowed = [p for p in inspect.signature(BASELINES[name]).parameters] or ["none"]
        raise ValueError(f"baseline {name!r} takes parameters {', '.join(allowed)}; got {', '.join(params)}") from None
