"""Rotation conversions: exp-map, matrix, quaternion, 6D; slerp.

Conventions (stated once, used everywhere):
- Matrices act on column vectors: ``v_parent = R @ v_child``.
- Quaternions are ``(w, x, y, z)``, unit norm.
- An exp-map is ``axis * angle`` [rad].
- 6D is the first two columns of the matrix, flattened as ``(c0x, c0y, c0z, c1x, c1y, c1z)``
  (Zhou et al. 2019), turned back into a matrix by Gram-Schmidt.

NumPy functions take arrays of shape ``(..., k)`` and return ``(..., m)``. The two conversions that
the torch forward kinematics and the 6D model output need are also given for torch tensors.
"""

from __future__ import annotations

import numpy as np
import torch

__all__ = [
    "expmap_to_matrix",
    "matrix_to_expmap",
    "matrix_to_quat",
    "quat_to_matrix",
    "quat_to_expmap",
    "expmap_to_quat",
    "matrix_to_sixd",
    "sixd_to_matrix",
    "euler_to_matrix",
    "matrix_to_euler",
    "slerp",
    "quat_fix_sign",
    "expmap_to_matrix_torch",
    "sixd_to_matrix_torch",
]

_SMALL_ANGLE = 1e-8


def _skew(v: np.ndarray) -> np.ndarray:
    """(..., 3) → (..., 3, 3) cross-product matrices."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    zero = np.zeros_like(x)
    return np.stack(
        [
            np.stack([zero, -z, y], -1),
            np.stack([z, zero, -x], -1),
            np.stack([-y, x, zero], -1),
        ],
        -2,
    )


def expmap_to_matrix(r: np.ndarray) -> np.ndarray:
    """Rodrigues' formula. (..., 3) → (..., 3, 3)."""
    r = np.asarray(r, dtype=np.float64)
    theta2 = np.sum(r * r, -1)[..., None, None]
    small = theta2 < _SMALL_ANGLE**2
    theta = np.sqrt(np.where(small, 1.0, theta2))
    # sin(θ)/θ and (1 - cos θ)/θ², with their Taylor expansions near zero.
    a = np.where(small, 1.0 - theta2 / 6.0, np.sin(theta) / theta)
    b = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(theta)) / (theta * theta))
    k = _skew(r)
    return np.eye(3) + a * k + b * (k @ k)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) (w, x, y, z) → (..., 3, 3). The quaternion need not be normalised."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) → (..., 4) with w ≥ 0. Robust for every angle (Shepperd's method)."""
    m = np.asarray(m, dtype=np.float64)
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    # Four candidate solutions; take the best-conditioned one per element.
    cand = np.stack(
        [
            np.stack([1 + m00 + m11 + m22, m[..., 2, 1] - m[..., 1, 2],
                      m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1),
            np.stack([m[..., 2, 1] - m[..., 1, 2], 1 + m00 - m11 - m22,
                      m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0]], -1),
            np.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 0, 1] + m[..., 1, 0],
                      1 - m00 + m11 - m22, m[..., 1, 2] + m[..., 2, 1]], -1),
            np.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0],
                      m[..., 1, 2] + m[..., 2, 1], 1 - m00 - m11 + m22], -1),
        ],
        -2,
    )  # (..., 4 candidates, 4)
    diag = np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    best = np.argmax(diag, axis=-1)
    q = np.take_along_axis(cand, best[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return quat_fix_sign(q)


def quat_fix_sign(q: np.ndarray) -> np.ndarray:
    """Flip quaternions so that w ≥ 0 (the same rotation)."""
    return np.where(q[..., :1] < 0, -q, q)


def quat_to_expmap(q: np.ndarray) -> np.ndarray:
    """(..., 4) → (..., 3), angle in [0, π]."""
    q = quat_fix_sign(np.asarray(q, dtype=np.float64))
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    small = s < _SMALL_ANGLE
    scale = np.where(small, 2.0 / np.maximum(q[..., :1], _SMALL_ANGLE), angle / np.where(small, 1.0, s))
    return v * scale


def expmap_to_quat(r: np.ndarray) -> np.ndarray:
    """(..., 3) → (..., 4)."""
    r = np.asarray(r, dtype=np.float64)
    theta = np.linalg.norm(r, axis=-1, keepdims=True)
    half = 0.5 * theta
    # sin(θ/2)/θ → 1/2 as θ → 0
    factor = np.where(theta < _SMALL_ANGLE, 0.5 - theta**2 / 48.0, np.sin(half) / np.where(theta == 0, 1, theta))
    return np.concatenate([np.cos(half), r * factor], -1)


def matrix_to_expmap(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) → (..., 3), through the quaternion (stable near 0 and π)."""
    return quat_to_expmap(matrix_to_quat(m))


def matrix_to_sixd(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) → (..., 6): the first two columns."""
    m = np.asarray(m)
    return np.concatenate([m[..., :, 0], m[..., :, 1]], -1)


def sixd_to_matrix(d: np.ndarray) -> np.ndarray:
    """(..., 6) → (..., 3, 3) by Gram-Schmidt."""
    d = np.asarray(d, dtype=np.float64)
    a, b = d[..., :3], d[..., 3:]
    c0 = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b - np.sum(c0 * b, -1, keepdims=True) * c0
    c1 = b / np.linalg.norm(b, axis=-1, keepdims=True)
    c2 = np.cross(c0, c1)
    return np.stack([c0, c1, c2], -1)


def _axis_matrix(axis: str, angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    one, zero = np.ones_like(angle), np.zeros_like(angle)
    rows = {
        "x": [[one, zero, zero], [zero, c, -s], [zero, s, c]],
        "y": [[c, zero, s], [zero, one, zero], [-s, zero, c]],
        "z": [[c, -s, zero], [s, c, zero], [zero, zero, one]],
    }[axis]
    return np.stack([np.stack(r, -1) for r in rows], -2)


def euler_to_matrix(angles: np.ndarray, order: str) -> np.ndarray:
    """Intrinsic rotations applied in ``order`` (e.g. "zyx": R = Rz @ Ry @ Rx). Angles [rad], (..., 3)."""
    order = order.lower()
    if sorted(order) != ["x", "y", "z"]:
        raise ValueError(f"rotation order must be a permutation of 'xyz', got {order!r}")
    angles = np.asarray(angles, dtype=np.float64)
    m = _axis_matrix(order[0], angles[..., 0])
    for i in (1, 2):
        m = m @ _axis_matrix(order[i], angles[..., i])
    return m


def matrix_to_euler(m: np.ndarray, order: str) -> np.ndarray:
    """Inverse of :func:`euler_to_matrix` (middle angle in [-π/2, π/2]). (..., 3, 3) → (..., 3) [rad]."""
    order = order.lower()
    if sorted(order) != ["x", "y", "z"]:
        raise ValueError(f"rotation order must be a permutation of 'xyz', got {order!r}")
    i, j, k = ("xyz".index(a) for a in order)
    # Sign of the permutation decides the signs in the closed form.
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    m = np.asarray(m, dtype=np.float64)
    mid = np.arcsin(np.clip(sign * m[..., i, k], -1.0, 1.0))
    first = np.arctan2(-sign * m[..., j, k], m[..., k, k])
    last = np.arctan2(-sign * m[..., i, j], m[..., i, i])
    # Gimbal lock: put everything into the first angle.
    locked = np.abs(np.cos(mid)) < 1e-9
    first = np.where(locked, np.arctan2(sign * m[..., k, j], m[..., j, j]), first)
    last = np.where(locked, 0.0, last)
    return np.stack([first, mid, last], -1)


def slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """Spherical interpolation between unit quaternions (..., 4) at fraction t ∈ [0, 1] (broadcast)."""
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)[..., None] if np.ndim(t) else np.float64(t)
    dot = np.sum(q0 * q1, -1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)  # shortest path
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_theta = np.sin(theta)
    near = sin_theta < 1e-6
    safe = np.where(near, 1.0, sin_theta)
    w0 = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    w1 = np.where(near, t, np.sin(t * theta) / safe)
    q = w0 * q0 + w1 * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def expmap_to_matrix_torch(r: torch.Tensor) -> torch.Tensor:
    """Differentiable Rodrigues' formula. (..., 3) → (..., 3, 3)."""
    theta2 = (r * r).sum(-1, keepdim=True)[..., None]  # (..., 1, 1)
    small = theta2 < _SMALL_ANGLE**2
    theta = torch.sqrt(torch.where(small, torch.ones_like(theta2), theta2))
    # sin(θ)/θ and (1-cos θ)/θ² with Taylor expansions near zero (finite gradients at 0).
    a = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(theta)) / (theta * theta))
    x, y, z = r.unbind(-1)
    zero = torch.zeros_like(x)
    k = torch.stack(
        [torch.stack([zero, -z, y], -1), torch.stack([z, zero, -x], -1), torch.stack([-y, x, zero], -1)], -2
    )
    eye = torch.eye(3, dtype=r.dtype, device=r.device).expand(k.shape)
    return eye + a * k + b * (k @ k)


def sixd_to_matrix_torch(d: torch.Tensor) -> torch.Tensor:
    """Differentiable Gram-Schmidt. (..., 6) → (..., 3, 3)."""
    a, b = d[..., :3], d[..., 3:]
    c0 = torch.nn.functional.normalize(a, dim=-1)
    c1 = torch.nn.functional.normalize(b - (c0 * b).sum(-1, keepdim=True) * c0, dim=-1)
    c2 = torch.cross(c0, c1, dim=-1)
    return torch.stack([c0, c1, c2], -1)
