"""Batched 3-D helpers over a leading sample axis (vectors (N, 3), matrices (N, 3, 3)).

Quaternions are unit and scalar-first, e = (e0, e1, e2, e3), as in docs/columns.md
(MuJoCo's order; Pinocchio's is (x, y, z, w): convert at the engine boundary). The SO(3)
log map (`rotvec`), its inverse right Jacobian (`jlog_inv`) and `z_to_w` serve the
closed-loop core's closure rows (`closed_loop.closure_rows`).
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


def rotvec(rot):
    """Rotation vectors log(R) of rotation matrices (..., 3, 3) -> (..., 3) [rad].

    Shepperd's quaternion extraction (the largest of 4 w^2, 4 x^2, 4 y^2, 4 z^2 first: no
    loss near a half turn), w >= 0, then theta = 2 atan2(|v|, w) along v / |v| (2 v / w near
    zero). When w is the largest everywhere (rotations under 2 pi / 3: closed or nearly
    closed loops) only that case is computed.
    """
    r = rot
    tr = r[..., 0, 0] + r[..., 1, 1] + r[..., 2, 2]
    cand = np.stack([tr, r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]], axis=-1)
    big = np.argmax(cand, axis=-1)
    d21, d02, d10 = (r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0],
                     r[..., 1, 0] - r[..., 0, 1])
    if np.all(big == 0):
        s = np.sqrt(1.0 + tr)  # = 2 w
        q = np.stack([s, d21 / s, d02 / s, d10 / s], axis=-1)
    else:
        s = np.sqrt(np.maximum(1.0 + 2.0 * np.take_along_axis(cand, big[..., None],
                                                              -1)[..., 0] - tr, 0.0))
        s21, s02, s10 = (r[..., 2, 1] + r[..., 1, 2], r[..., 0, 2] + r[..., 2, 0],
                         r[..., 1, 0] + r[..., 0, 1])
        q = np.empty(r.shape[:-2] + (4,))  # (w, x, y, z) up to a positive factor
        cases = [(s, d21 / s, d02 / s, d10 / s), (d21 / s, s, s10 / s, s02 / s),
                 (d02 / s, s10 / s, s, s21 / s), (d10 / s, s02 / s, s21 / s, s)]
        for case, values in enumerate(cases):
            mask = big == case
            if np.any(mask):
                q[mask] = np.stack([v[mask] for v in values], axis=-1)
        q *= np.where(q[..., :1] < 0.0, -1.0, 1.0)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    v = q[..., 1:]
    nv = np.sqrt(np.sum(v * v, axis=-1))
    w = q[..., 0]
    small = nv < 1e-8  # theta / |v| = 2 atan2(|v|, w) / |v| = 2 / w (1 + O(|v|^2))
    scale = np.where(small, 2.0 / np.where(small, w, 1.0),
                     2.0 * np.arctan2(nv, w) / np.where(small, 1.0, nv))
    return v * scale[..., None]


def jlog_inv(r):
    """Inverse right Jacobian of SO(3) at rotation vectors r (..., 3): d log(R)/dt = J^-1 omega.

    J^-1 = I + K/2 + g(th) K^2, K = [r]x, g = 1/th^2 - (1 + cos th) / (2 th sin th).
    """
    th = np.linalg.norm(r, axis=-1)
    k = skew(r)
    kk = k @ k
    small = th < 1e-6
    safe = np.where(small, 1.0, th)
    coef = np.where(small, 1.0 / 12.0,
                    1.0 / safe**2 - (1.0 + np.cos(safe)) / (2.0 * safe * np.sin(safe)))
    return np.eye(3) + 0.5 * k + coef[..., None, None] * kk


def z_to_w(w):
    """Rotation vectors (x, y components) of the shortest rotations taking e_z to w, (..., 2).

    w: unit vectors (..., 3); w = -e_z: a half turn about x.
    """
    axis = np.stack([-w[..., 1], w[..., 0]], -1)
    s = np.hypot(axis[..., 0], axis[..., 1])
    angle = np.arctan2(s, w[..., 2])
    out = axis * np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 1.0)[..., None]
    flipped = (s < 1e-12) & (w[..., 2] < 0.0)  # w = -e_z: a half turn about x
    if np.any(flipped):
        out[flipped] = np.stack([angle[flipped], np.zeros(np.count_nonzero(flipped))], -1)
    return out
