"""Rotations over a leading sample axis (matrices (..., 3, 3), quaternions (..., 4)).

Quaternions are unit and scalar-first, e = (e0, e1, e2, e3), as in docs/columns.md
(MuJoCo's order; Pinocchio's is (x, y, z, w): convert at the engine boundary). Both
conversions are `scipy.spatial.transform.Rotation`'s; ``R @ x_body`` gives the vector in the
outer frame. The SO(3) log map (`rotvec`), its inverse right Jacobian (`jlog_inv`), `z_to_w`
and `skew` serve the closed-loop core's closure rows (`closed_loop.closure_rows`).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def quat_to_rot(e):
    """Rotation matrices of unit quaternions (scalar first, either sign), shape (..., 3, 3)."""
    e = np.asarray(e, dtype=float)
    rot = Rotation.from_quat(e.reshape(-1, 4), scalar_first=True).as_matrix()
    return rot.reshape(e.shape[:-1] + (3, 3))


def rot_to_quat(R):
    """Unit quaternions (scalar first, e0 >= 0) of rotation matrices, shape (..., 4).

    Accurate for every rotation, half turns (e0 = 0) included: scipy takes the largest of the
    four squared components as the pivot.
    """
    R = np.asarray(R, dtype=float)
    e = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat(canonical=True, scalar_first=True)
    return e.reshape(R.shape[:-2] + (4,))


def skew(v):
    """Cross-product matrices [v]x of vectors (..., 3) -> (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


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
