"""Component-first batched 3-D helpers: the fast layout of the 3-RPS model.

The public functions of the package use a leading sample axis ((N, 3) vectors, as in
`geometry.spatial`). The 3-RPS model computes internally with the sample axis *last* and
the components *first*, so that every component is a contiguous row and a cross product is six
contiguous multiplications:

* vector ``(3, ..., N)`` (e.g. one per leg: ``(3, 3, N)``, components then legs);
* matrix ``(3, 3, ..., N)`` (row, column);
* quaternion ``(4, N)``, scalar first, unit;
* scalar per leg ``(3, N)``.

A constant vector per leg (shape (3 legs, 3) in the parameters) is ``(3, 3, 1)`` here: ``rows``
transposes it. `to_samples_first` converts results back for the public API.
"""

from __future__ import annotations

import numpy as np

from . import spatial


def rows(a):
    """A (legs, 3) constant as components-first (3, legs, 1)."""
    return np.ascontiguousarray(np.asarray(a, dtype=float).T)[..., None]


def cross(a, b):
    """Cross product of component-first vectors (3, ...), broadcast."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    np.multiply(a[1], b[2], out=out[0])
    out[0] -= a[2] * b[1]
    np.multiply(a[2], b[0], out=out[1])
    out[1] -= a[0] * b[2]
    np.multiply(a[0], b[1], out=out[2])
    out[2] -= a[1] * b[0]
    return out


def dot(a, b):
    """Dot product of component-first vectors, shape (...)."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def matvec(R, v):
    """``R v`` for R (3, 3, ...) and v (3, ...) -> (3, ...)."""
    return R[:, 0] * v[0] + R[:, 1] * v[1] + R[:, 2] * v[2]


def matvec_t(R, v):
    """``R^T v`` for R (3, 3, ...) and v (3, ...) -> (3, ...)."""
    return R[0] * v[0] + R[1] * v[1] + R[2] * v[2]


def matmul_t(A, B):
    """``A^T B`` for A, B (3, 3, ...) -> (3, 3, ...)."""
    return A[0][:, None] * B[0][None] + A[1][:, None] * B[1][None] + A[2][:, None] * B[2][None]


def quat_to_rot(e):
    """Rotation matrices (3, 3, N) of unit quaternions (4, N) (as `spatial.quat_to_rot`)."""
    e0, e1, e2, e3 = e
    out = np.empty((3, 3) + e.shape[1:])
    out[0, 0] = 1 - 2 * (e2 * e2 + e3 * e3)
    out[0, 1] = 2 * (e1 * e2 - e0 * e3)
    out[0, 2] = 2 * (e1 * e3 + e0 * e2)
    out[1, 0] = 2 * (e1 * e2 + e0 * e3)
    out[1, 1] = 1 - 2 * (e1 * e1 + e3 * e3)
    out[1, 2] = 2 * (e2 * e3 - e0 * e1)
    out[2, 0] = 2 * (e1 * e3 - e0 * e2)
    out[2, 1] = 2 * (e2 * e3 + e0 * e1)
    out[2, 2] = 1 - 2 * (e1 * e1 + e2 * e2)
    return out


def quat_mul(a, b):
    """Hamilton product a * b of quaternions (4, ...) (as `spatial.quat_mul`)."""
    a0, a1, a2, a3 = a
    b0, b1, b2, b3 = b
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[0] = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
    out[1] = a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2
    out[2] = a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1
    out[3] = a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0
    return out


def rotvec_quat(phi):
    """Unit quaternion (4, N) of the rotation vector phi [rad] (3, N)."""
    angle = np.sqrt(dot(phi, phi))
    half = 0.5 * angle
    small = angle <= 1e-8
    s = np.sin(half) / np.where(small, 1.0, angle)
    if small.any():
        s[small] = 0.5 - angle[small] ** 2 / 48  # sin(a/2)/a near 0
    out = np.empty((4,) + phi.shape[1:])
    out[0] = np.cos(half)
    out[1:] = s * phi
    return out


def rot_to_quat(R):
    """Unit quaternions (4, N), e0 >= 0, of rotation matrices (3, 3, N).

    ``e0 = sqrt(1 + tr R) / 2`` and ``eps = (R32 - R23, R13 - R31, R21 - R12) / (4 e0)`` where
    that branch is accurate (tr R >= 0, e0 >= 1/2); Shepperd's method (`spatial.rot_to_quat`)
    for the others.
    """
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    e0 = 0.5 * np.sqrt(np.maximum(1.0 + tr, 0.0))
    out = np.empty((4,) + tr.shape)
    out[0] = e0
    with np.errstate(divide="ignore", invalid="ignore"):
        k = 0.25 / e0
    out[1] = (R[2, 1] - R[1, 2]) * k
    out[2] = (R[0, 2] - R[2, 0]) * k
    out[3] = (R[1, 0] - R[0, 1]) * k
    out /= np.sqrt(out[0] ** 2 + dot(out[1:], out[1:]))
    low = tr < 0.0
    if low.any():
        out[:, low] = spatial.rot_to_quat(np.moveaxis(R[..., low], -1, 0)).T
    return out


def to_samples_first(a, kind="vector"):
    """A component-first array in the public (samples-first) layout, C-contiguous.

    Args:
        a: Array with the sample axis last.
        kind: ``"vector"`` (3, N) -> (N, 3) and (3, L, N) -> (N, L, 3) (any leading component
            axes reversed: per-leg scalars (L, N) -> (N, L) too); ``"matrix"``
            (3, 3, N) -> (N, 3, 3) and (3, 3, L, N) -> (N, L, 3, 3).
    """
    if kind == "matrix":
        axes = (a.ndim - 1,) + tuple(range(a.ndim - 2, 1, -1)) + (0, 1)
    else:
        axes = tuple(range(a.ndim - 1, -1, -1))
    return np.ascontiguousarray(np.transpose(a, axes))


def to_components_first(a, kind="vector"):
    """Inverse of `to_samples_first`."""
    if kind == "matrix":
        n = a.ndim
        axes = (n - 2, n - 1) + tuple(range(n - 3, 0, -1)) + (0,)
    else:
        axes = tuple(range(a.ndim - 1, -1, -1))
    return np.ascontiguousarray(np.transpose(a, axes))


def solve4(M, r):
    """Solution of 4 x 4 systems ``M y = r`` by the adjugate (2 x 2 minors, Laplace expansion).

    Args:
        M: Matrices (4, 4, N) (row, column).
        r: Right sides (4, N).

    Returns:
        ``(y (4, N), det (N,))``; y is non-finite where det = 0.
    """
    (m00, m01, m02, m03), (m10, m11, m12, m13), (m20, m21, m22, m23), (m30, m31, m32, m33) = M
    s0, s1, s2 = m00 * m11 - m10 * m01, m00 * m12 - m10 * m02, m00 * m13 - m10 * m03
    s3, s4, s5 = m01 * m12 - m11 * m02, m01 * m13 - m11 * m03, m02 * m13 - m12 * m03
    c5, c4, c3 = m22 * m33 - m32 * m23, m21 * m33 - m31 * m23, m21 * m32 - m31 * m22
    c2, c1, c0 = m20 * m33 - m30 * m23, m20 * m32 - m30 * m22, m20 * m31 - m30 * m21
    det = s0 * c5 - s1 * c4 + s2 * c3 + s3 * c2 - s4 * c1 + s5 * c0
    r0, r1, r2, r3 = r
    y = np.empty_like(r)
    y[0] = ((m11 * c5 - m12 * c4 + m13 * c3) * r0 + (-m01 * c5 + m02 * c4 - m03 * c3) * r1
            + (m31 * s5 - m32 * s4 + m33 * s3) * r2 + (-m21 * s5 + m22 * s4 - m23 * s3) * r3)
    y[1] = ((-m10 * c5 + m12 * c2 - m13 * c1) * r0 + (m00 * c5 - m02 * c2 + m03 * c1) * r1
            + (-m30 * s5 + m32 * s2 - m33 * s1) * r2 + (m20 * s5 - m22 * s2 + m23 * s1) * r3)
    y[2] = ((m10 * c4 - m11 * c2 + m13 * c0) * r0 + (-m00 * c4 + m01 * c2 - m03 * c0) * r1
            + (m30 * s4 - m31 * s2 + m33 * s0) * r2 + (-m20 * s4 + m21 * s2 - m23 * s0) * r3)
    y[3] = ((-m10 * c3 + m11 * c1 - m12 * c0) * r0 + (m00 * c3 - m01 * c1 + m02 * c0) * r1
            + (-m30 * s3 + m31 * s1 - m32 * s0) * r2 + (m20 * s3 - m21 * s1 + m22 * s0) * r3)
    with np.errstate(divide="ignore", invalid="ignore"):
        y /= det
    return y, det
