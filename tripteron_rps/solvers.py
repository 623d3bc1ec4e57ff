"""The closed-loop core's linear algebra: the one minimum-norm step and the LU fast path.

`min_norm` (SVD: rank-robust, redundant rows legal, null space and consistency) serves
Newton, the rates and the force solve of `tripteron_rps.closed_loop`; `solve_small` and
`PassiveLU` are the LU fast path where a block is square and regular (LAPACK called directly).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dgesv as _dgesv
from scipy.linalg.lapack import dgetrf as _dgetrf
from scipy.linalg.lapack import dgetrs as _dgetrs

#: Relative singular-value threshold of every rank decision [-].
RANK_RTOL = 1e-9
#: Consistency gate: |A x - b| <= CONSISTENCY_RTOL * max(|b|, |A| |x|) (round-off of the solve).
CONSISTENCY_RTOL = 1e-9


class ClosedLoopError(ValueError):
    """A closed-loop solve that has no unique, consistent answer (message for the user)."""


@dataclass
class MinNorm:
    """Minimum-norm solution of A x = b (`min_norm`).

    Attributes:
        x: Solution, shape (n_x,).
        rank: Numerical rank (singular values above RANK_RTOL * s_max).
        s: Singular values of A, descending.
        null: Orthonormal basis of the null space of A, shape (n_x, n_x - rank).
        residual: |A x - b|.
        scale: max(|b|, |A| |x|), the size round-off is relative to.
    """

    x: np.ndarray
    rank: int
    s: np.ndarray
    null: np.ndarray
    residual: float
    scale: float

    @property
    def consistent(self):
        """True when A x = b holds to round-off (redundant rows that agree), every sample."""
        return bool(np.all(self.residual <= CONSISTENCY_RTOL * self.scale))


def min_norm(a, b, rtol=RANK_RTOL, svd=None):
    """The one minimum-norm step: x = A^+ b by SVD, with rank, null space and residual.

    `a` (m, n) and `b` (m,), or a batch: `a` (N, m, n), `b` (N, m); a batch must have one
    rank (then `rank` is an int and `residual`, `scale` are (N,) arrays). `svd`: A's
    ``np.linalg.svd(a)`` when the caller has it (one factorization for several right-hand
    sides: the velocity and the acceleration).

    Raises:
        ClosedLoopError: the rank changes within a batch.
    """
    batch = a.ndim == 3
    a, b = (a, b) if batch else (a[None], b[None])
    if a.shape[1] == 0 or a.shape[2] == 0:  # no rows or no unknowns: x = 0
        n, m, k = a.shape
        u, s, vt = np.zeros((n, m, m)), np.zeros((n, 0)), np.broadcast_to(np.eye(k), (n, k, k))
        for i in range(n):
            u[i] = np.eye(m)
    elif svd is not None:
        u, s, vt = svd if batch else (x[None] for x in svd)
    else:
        u, s, vt = np.linalg.svd(a)
    ranks = np.sum(s > rtol * s[:, :1], axis=1) if s.shape[1] else np.zeros(len(a), int)
    if np.any(ranks != ranks[0]):
        raise ClosedLoopError(f"the rank changes along the samples: {sorted(set(ranks))}")
    rank = int(ranks[0])
    coef = np.einsum("nir,ni->nr", u[:, :, :rank], b) / s[:, :rank]
    x = np.einsum("nrj,nr->nj", vt[:, :rank], coef)
    residual = np.linalg.norm(np.einsum("nij,nj->ni", a, x) - b, axis=1)
    scale = np.maximum(np.linalg.norm(b, axis=1),
                       (s[:, 0] if s.shape[1] else 0.0) * np.linalg.norm(x, axis=1))
    null = vt[:, rank:].transpose(0, 2, 1)
    if batch:
        return MinNorm(x, rank, s, null, residual, scale)
    return MinNorm(x[0], rank, s[0], null[0], float(residual[0]), float(scale[0]))


def solve_small(a, b):
    """Solve a x = b by LU (square) or the normal equations (tall, consistent, full rank).

    LAPACK ``dgesv`` called directly (numpy's `solve` costs ~10 us per small system in its
    Python checks, dgesv ~1.3 us: this runs once per Newton step). cond(a)^2 stays small for
    these mechanisms; a singular system falls back to least squares.
    """
    if a.shape[0] == a.shape[1]:
        x, info = _dgesv(a, b)[2:]
    else:
        x, info = _dgesv(np.dot(a.T, a), np.dot(a.T, b))[2:]
    if info == 0:
        return x
    return np.linalg.lstsq(a, b, rcond=None)[0]


class PassiveLU:
    """LU factors of a square, regular passive block J[:, free] (the fast path).

    One factorization per sample serves `rates` (velocity, acceleration) and `solve_forces`
    (the multipliers); LAPACK ``dgetrf``/``dgetrs`` called directly (~1 us each).

    Raises:
        ClosedLoopError: the block is exactly singular.
    """

    def __init__(self, jac_passive):
        self.size = jac_passive.shape[1]
        if self.size == 0:  # no passive coordinate
            return
        self.lu, self.piv, info = _dgetrf(jac_passive)
        if info != 0:
            raise ClosedLoopError("the passive block of the constraint Jacobian is singular")

    def solve(self, b, transposed=False):
        """The solution x of J_p x = b (or of J_p^T x = b when `transposed`)."""
        if self.size == 0:
            return np.zeros(0)
        return _dgetrs(self.lu, self.piv, b, trans=1 if transposed else 0)[0]
