"""Motion metrics: MPJPE at horizons, and the LaFAN1 inbetweening metrics L2P, L2Q and NPSS.

All functions take NumPy arrays or torch tensors (converted to NumPy, float64).
"""

from __future__ import annotations

import numpy as np

__all__ = ["per_frame_mpjpe", "mpjpe_at", "l2p", "l2q", "npss", "HORIZONS_MS", "horizon_frames"]

HORIZONS_MS = (80, 160, 320, 400, 560, 1000)


def _np(a) -> np.ndarray:
    return a.detach().cpu().double().numpy() if hasattr(a, "detach") else np.asarray(a, dtype=np.float64)


def horizon_frames(horizons_ms: tuple[int, ...] = HORIZONS_MS, fps: float = 25.0) -> tuple[int, ...]:
    """1-based predicted-frame numbers of the horizons: 80 ms at 25 Hz is frame 2."""
    frames = tuple(round(ms * fps / 1000.0) for ms in horizons_ms)
    if any(f < 1 for f in frames):
        raise ValueError(f"horizons {horizons_ms} ms are shorter than one frame at {fps} Hz")
    return frames


def per_frame_mpjpe(pred, target) -> np.ndarray:
    """Mean per-joint L2 distance. (..., T, J, 3) → (..., T), in the inputs' unit."""
    pred, target = _np(pred), _np(target)
    if pred.shape != target.shape:
        raise ValueError(f"prediction {pred.shape} and target {target.shape} differ in shape")
    return np.linalg.norm(pred - target, axis=-1).mean(-1)


def mpjpe_at(pred: np.ndarray, target: np.ndarray, frames: tuple[int, ...]) -> np.ndarray:
    """MPJPE *at* the given 1-based future frames (not averaged up to them), averaged over the batch.

    Args:
        pred: (N, H, J, 3) predicted future frames.
        target: (N, H, J, 3) the true ones.
        frames: 1-based frame numbers, e.g. (2, 4, 8, 10, 14, 25).

    Returns:
        (len(frames),) errors in the inputs' unit.
    """
    err = per_frame_mpjpe(pred, target)  # (N, H)
    if max(frames) > err.shape[-1]:
        raise ValueError(f"horizon frame {max(frames)} beyond the {err.shape[-1]} predicted frames")
    return err[:, [f - 1 for f in frames]].mean(0)


def l2p(pred_pos, target_pos, mean, std) -> float:
    """L2P: global positions (N, T, J, 3) flattened per frame, normalised by training mean/std, per-frame
    L2 norm, then the mean over frames and windows."""
    pred, target = _np(pred_pos), _np(target_pos)
    n, t = pred.shape[:2]
    mean, std = _np(mean).reshape(-1), _np(std).reshape(-1)
    a = (pred.reshape(n, t, -1) - mean) / std
    b = (target.reshape(n, t, -1) - mean) / std
    return float(np.linalg.norm(a - b, axis=-1).mean())


def l2q(pred_quat, target_quat) -> float:
    """L2Q: global quaternions (N, T, J, 4); per frame the root of the summed squared difference, then the mean.

    Quaternions are sign-aligned with the target first, so q and -q count as equal.
    """
    pred, target = _np(pred_quat), _np(target_quat)
    sign = np.where(np.sum(pred * target, -1, keepdims=True) < 0, -1.0, 1.0)
    diff = (pred * sign - target).reshape(pred.shape[0], pred.shape[1], -1)
    return float(np.linalg.norm(diff, axis=-1).mean())


def npss(pred, target) -> float:
    """Normalised Power Spectrum Similarity (Gopalakrishnan et al. 2019) on (N, T, D) features
    (global quaternions flattened): power spectra along time, normalised per dimension, cumulative
    sums, L1 earth-mover distance per dimension, weighted by the ground truth's total power."""
    pred, target = _np(pred), _np(target)
    pred = pred.reshape(pred.shape[0], pred.shape[1], -1)
    target = target.reshape(target.shape[0], target.shape[1], -1)
    power_pred = np.abs(np.fft.fft(pred, axis=1)) ** 2
    power_true = np.abs(np.fft.fft(target, axis=1)) ** 2
    total_true = power_true.sum(1, keepdims=True)  # (N, 1, D)
    norm_pred = power_pred / np.maximum(power_pred.sum(1, keepdims=True), 1e-12)
    norm_true = power_true / np.maximum(total_true, 1e-12)
    emd = np.abs(np.cumsum(norm_pred, 1) - np.cumsum(norm_true, 1)).sum(1)  # (N, D)
    weights = total_true[:, 0, :]
    return float((emd * weights).sum() / np.maximum(weights.sum(), 1e-12))
