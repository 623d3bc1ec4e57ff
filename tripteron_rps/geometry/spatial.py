"""Batched 3-D helpers over a leading sample axis (vectors (N, 3), matrices (N, 3, 3)).

Quaternions are unit and scalar-first, e = (e0, e1, e2, e3), as in docs/columns.md
(MuJoCo's order; Pinocchio's is (x, y, z, w): convert at the engine boundary).
"""

from __future__ import annotations

import numpy as np


def dot(a, b):
    """Row-wise dot product of (..., 3) arrays, shape (...)."""
    return np.einsum("...i,...i->...", a, b)


def cross(a, b):
    """Row-wise cross product of (..., 3) arrays."""
    return np.cross(a, b)


def normalize(v):
    """Unit vectors along the rows of `v`, shape (..., 3)."""
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def skew(v):
    """Cross-product matrices: ``skew(v) @ w == cross(v, w)``; shape (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def quat_to_rot(e):
    """Rotation matrices of unit quaternions (scalar first), shape (..., 3, 3).

    ``R @ x_body`` gives the vector in the outer frame (Nikravesh's eq. 6.90 form).
    """
    e = np.asarray(e, dtype=float)
    e0, e1, e2, e3 = np.moveaxis(e, -1, 0)
    out = np.empty(e.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1 - 2 * (e2 * e2 + e3 * e3)
    out[..., 0, 1] = 2 * (e1 * e2 - e0 * e3)
    out[..., 0, 2] = 2 * (e1 * e3 + e0 * e2)
    out[..., 1, 0] = 2 * (e1 * e2 + e0 * e3)
    out[..., 1, 1] = 1 - 2 * (e1 * e1 + e3 * e3)
    out[..., 1, 2] = 2 * (e2 * e3 - e0 * e1)
    out[..., 2, 0] = 2 * (e1 * e3 - e0 * e2)
    out[..., 2, 1] = 2 * (e2 * e3 + e0 * e1)
    out[..., 2, 2] = 1 - 2 * (e1 * e1 + e2 * e2)
    return out


def rot_to_quat(R):
    """Unit quaternions (scalar first, e0 >= 0) of rotation matrices, shape (..., 4).

    Uses the largest-diagonal branch per sample (Shepperd's method), so it is accurate for
    every rotation, including half turns where e0 = 0.
    """
    R = np.asarray(R, dtype=float)
    tr = np.trace(R, axis1=-2, axis2=-1)
    d = np.stack([tr, R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]], axis=-1)
    k = np.argmax(d, axis=-1)
    q = np.empty(R.shape[:-2] + (4,))
    # four candidate quaternions (each exact where its pivot is largest)
    s0 = np.sqrt(np.maximum(1 + tr, 1e-300)) * 2
    c0 = np.stack([s0 / 4, (R[..., 2, 1] - R[..., 1, 2]) / s0, (R[..., 0, 2] - R[..., 2, 0]) / s0,
                   (R[..., 1, 0] - R[..., 0, 1]) / s0], axis=-1)
    s1 = np.sqrt(np.maximum(1 + 2 * R[..., 0, 0] - tr, 1e-300)) * 2
    c1 = np.stack([(R[..., 2, 1] - R[..., 1, 2]) / s1, s1 / 4, (R[..., 0, 1] + R[..., 1, 0]) / s1,
                   (R[..., 0, 2] + R[..., 2, 0]) / s1], axis=-1)
    s2 = np.sqrt(np.maximum(1 + 2 * R[..., 1, 1] - tr, 1e-300)) * 2
    c2 = np.stack([(R[..., 0, 2] - R[..., 2, 0]) / s2, (R[..., 0, 1] + R[..., 1, 0]) / s2, s2 / 4,
                   (R[..., 1, 2] + R[..., 2, 1]) / s2], axis=-1)
    s3 = np.sqrt(np.maximum(1 + 2 * R[..., 2, 2] - tr, 1e-300)) * 2
    c3 = np.stack([(R[..., 1, 0] - R[..., 0, 1]) / s3, (R[..., 0, 2] + R[..., 2, 0]) / s3,
                   (R[..., 1, 2] + R[..., 2, 1]) / s3, s3 / 4], axis=-1)
    q = np.choose(k[..., None], [c0, c1, c2, c3])
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def quat_mul(a, b):
    """Hamilton product a * b of scalar-first quaternions, shape (..., 4)."""
    a0, a1, a2, a3 = np.moveaxis(np.asarray(a, dtype=float), -1, 0)
    b0, b1, b2, b3 = np.moveaxis(np.asarray(b, dtype=float), -1, 0)
    return np.stack([
        a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
        a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
        a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
        a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
    ], axis=-1)
