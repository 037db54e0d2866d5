"""The LaFAN1 inbetweening benchmark's metrics and its two baselines, as its reference code defines them.

- L2Q: per frame, the root of the summed squared difference of the global quaternions (joints × 4), then the
  mean over frames and windows. No sign alignment: a method must keep its quaternions' signs continuous (the
  ground truth's are, being products of sign-continuous local quaternions).
- L2P: global positions, normalised by the training statistics, per-frame L2 norm, then the mean
  (:func:`unimask.metrics.l2p`).
- NPSS: on the flattened global quaternions, the squared *real part* of the FFT along time as the power,
  normalised per dimension, cumulative sums, L1 earth-mover distance per dimension, averaged with the
  ground truth's total power as weights. (:func:`unimask.metrics.npss` differs: |FFT|², sign-free.)

Baselines on a window (N, T, ...) with ``n_past`` past frames and the keyframe at ``n_past + n``:
zero-velocity holds the last past frame's local quaternions and root; interpolation lerps the root and
slerps each local quaternion between the last past frame and the keyframe. Both go through forward
kinematics, as the benchmark does.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from unimask.data.lafan1 import N_PAST, Windows, global_pose
from unimask.metrics import l2p
from unimask.rotations import slerp

__all__ = ["l2q", "l2p", "npss", "Transition", "zero_velocity", "interpolation", "score"]


def l2q(pred_quat: np.ndarray, true_quat: np.ndarray) -> float:
    """(N, T, J, 4) global quaternions → the benchmark's L2Q (signs count)."""
    diff = np.asarray(pred_quat, np.float64) - np.asarray(true_quat, np.float64)
    return float(np.sqrt(np.sum(diff.reshape(diff.shape[0], diff.shape[1], -1) ** 2, -1)).mean())


def npss(pred: np.ndarray, true: np.ndarray) -> float:
    """(N, T, ...) features (global quaternions) → the benchmark's NPSS."""
    pred = np.asarray(pred, np.float64).reshape(pred.shape[0], pred.shape[1], -1)
    true = np.asarray(true, np.float64).reshape(true.shape[0], true.shape[1], -1)
    power_true = np.real(np.fft.fft(true, axis=1)) ** 2
    power_pred = np.real(np.fft.fft(pred, axis=1)) ** 2
    total_true = power_true.sum(1)  # (N, D)
    cdf_true = np.cumsum(power_true / total_true[:, None], 1)
    cdf_pred = np.cumsum(power_pred / power_pred.sum(1)[:, None], 1)
    emd = np.abs(cdf_pred - cdf_true).sum(1)  # (N, D)
    return float(np.average(emd, weights=total_true))


class Transition(NamedTuple):
    """A method's transition frames: global quaternions (N, n, J, 4) and positions (N, n, J, 3) [m]."""

    global_quat: np.ndarray
    global_pos: np.ndarray


def _frames(n: int, n_past: int) -> slice:
    return slice(n_past, n_past + n)


def truth(windows: Windows, n: int, n_past: int = N_PAST) -> Transition:
    """The ground truth's ``n`` transition frames."""
    f = _frames(n, n_past)
    return Transition(windows.global_quat[:, f], windows.global_pos[:, f])


def zero_velocity(windows: Windows, n: int, n_past: int = N_PAST) -> Transition:
    """The last past frame held for the ``n`` transition frames."""
    last = n_past - 1
    quat = np.repeat(windows.local_quat[:, last:last + 1], n, axis=1)
    root = np.repeat(windows.root_pos[:, last:last + 1], n, axis=1)
    return Transition(*global_pose(windows.skeleton, quat, root))


def interpolation(windows: Windows, n: int, n_past: int = N_PAST) -> Transition:
    """Root lerp and local-quaternion slerp from the last past frame to the keyframe at ``n_past + n``."""
    last, key = n_past - 1, n_past + n
    w = np.linspace(0.0, 1.0, n + 2)[1:-1]  # (n,): the benchmark's weights of the transition frames
    q0, q1 = windows.local_quat[:, last:last + 1], windows.local_quat[:, key:key + 1]  # (N, 1, J, 4)
    quat = slerp(q0, q1, w[None, :, None])
    r0, r1 = windows.root_pos[:, last:last + 1], windows.root_pos[:, key:key + 1]
    root = r0 + w[None, :, None] * (r1 - r0)
    return Transition(*global_pose(windows.skeleton, quat, root))


def score(pred: Transition, true: Transition, x_mean: np.ndarray, x_std: np.ndarray) -> dict[str, float]:
    """{"L2Q", "L2P", "NPSS"} of one method at one transition length."""
    return {"L2Q": l2q(pred.global_quat, true.global_quat),
            "L2P": l2p(pred.global_pos, true.global_pos, x_mean, x_std),
            "NPSS": npss(pred.global_quat, true.global_quat)}
