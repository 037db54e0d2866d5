"""X_fill and X_ref: what the model sees in place of hidden joints, and what its output is added to.

Masks follow the convention of :mod:`unimask.masks`: ``visible`` is a bool tensor (B, T, J), True = observed.

``fill_missing`` completes every hidden entry from the visible entries of the *same joint* only:

- between two visible frames: linear interpolation in time;
- after the last visible frame: the last visible value repeated;
- before the first visible frame: the first visible value repeated;
- a joint never visible in the window: 0 (the data mean once the model has normalised its input).

Hidden entries are only ever *selected away* (gather from visible frame indices, ``torch.where``), never
multiplied by a zero weight, so their values — NaN and inf included — cannot reach the output.
"""

from __future__ import annotations

import torch

__all__ = ["fill_missing", "reference_motion"]


def _check(x: torch.Tensor, visible: torch.Tensor) -> None:
    if x.ndim != 4:
        raise ValueError(f"x must be (B, T, J, C), got shape {tuple(x.shape)}")
    if visible.shape != x.shape[:3]:
        raise ValueError(f"visible must be (B, T, J) = {tuple(x.shape[:3])}, got {tuple(visible.shape)}")
    if visible.dtype != torch.bool:
        raise TypeError(f"visible must be a bool tensor (True = visible), got {visible.dtype}")


def fill_missing(x: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
    """X_fill: hidden entries interpolated / held from the visible ones, per joint, along time.

    Vectorised with cumulative max/min over frame indices: no Python loop over B, T or J.

    Args:
        x: (B, T, J, C) motion in any units; values at hidden entries are ignored.
        visible: (B, T, J) bool, True = observed.

    Returns:
        (B, T, J, C) X_fill, equal to ``x`` wherever ``visible`` (bit for bit).
    """
    _check(x, visible)
    B, T, J, C = x.shape
    frame = torch.arange(T, device=x.device).view(1, T, 1).expand(B, T, J)  # (B, T, J)
    # Index of the last visible frame at or before t (-1: none) and the first at or after t (T: none).
    prev = torch.where(visible, frame, -1).cummax(dim=1).values
    nxt = torch.where(visible, frame, T).flip(1).cummin(dim=1).values.flip(1)
    has_prev, has_next = prev >= 0, nxt < T
    lo = torch.where(has_prev, prev, nxt).clamp(0, T - 1)  # before the first visible: use the first
    hi = torch.where(has_next, nxt, prev).clamp(0, T - 1)  # after the last visible: hold the last
    span = (hi - lo).to(x.dtype)
    weight = torch.where(span > 0, (frame - lo).to(x.dtype) / span.clamp(min=1), 0.0)  # (B, T, J)
    x_lo = x.gather(1, lo.unsqueeze(-1).expand(B, T, J, C))
    x_hi = x.gather(1, hi.unsqueeze(-1).expand(B, T, J, C))
    filled = x_lo + weight.unsqueeze(-1) * (x_hi - x_lo)
    never_visible = ~visible.any(dim=1, keepdim=True)  # (B, 1, J)
    return torch.where(never_visible.unsqueeze(-1), torch.zeros((), dtype=x.dtype, device=x.device), filled)


def reference_motion(x_fill: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
    """X_ref for the delta strategy of the paper's Eq. 1, ``Y = f(X_fill) + X_ref``.

    The reference is X_fill itself. Per task that is the classic baseline the network then corrects:
    forecasting → the last observed pose held (zero-velocity, as in siMLPe's residual); inbetweening →
    linear interpolation between the past and the keyframe (the LaFAN1 interpolation baseline); observed
    entries → the observation itself, so ``f`` only learns a correction everywhere.

    Args:
        x_fill: (B, T, J, C) output of :func:`fill_missing`.
        visible: (B, T, J) bool, True = observed; checked for shape, kept so that another reference
            (e.g. one built only from the last observed frame) can be swapped in without changing callers.

    Returns:
        (B, T, J, C) X_ref (the same tensor as ``x_fill``).
    """
    _check(x_fill, visible)
    return x_fill
