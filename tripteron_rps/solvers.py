"""The closed-loop core's linear algebra: the one minimum-norm step and a small LU solve.

`min_norm` (batched SVD: rank-robust per sample, redundant rows legal, null space and
consistency; LU where a batch is square and regular) serves Newton, the rates and the force
solve of `tripteron_rps.closed_loop`; `solve_small` is one small square (or tall, full
rank) solve by LAPACK called directly, for the special engines' hand-written Newton steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dgesv as _dgesv

#: Relative singular-value threshold of every rank decision [-].
RANK_RTOL = 1e-9
#: Consistency gate: |A x - b| <= CONSISTENCY_RTOL * max(|b|, |A| |x|) (round-off of the solve).
CONSISTENCY_RTOL = 1e-9


class ClosedLoopError(ValueError):
    """A closed-loop solve that has no unique, consistent answer (message for the user)."""


@dataclass
class MinNorm:
    """Minimum-norm solutions of N systems A x = b (`min_norm`).

    Attributes:
        x: Solutions, shape (N, n_x).
        rank: Numerical rank per system (singular values above rtol * s_max), (N,), or None
            (a Newton step: not decided).
        s: Singular values, descending, (N, min(m, n_x)), or None (not computed).
        vt: Right singular vectors (N, n_x, n_x), or None (a square system of full rank in
            every sample, solved by LU: no null space).
        residual: |A x - b| (N,), or None; scale: max(|b|, |A| |x|) (N,), the size round-off
            is relative to, or None.
    """

    x: np.ndarray
    rank: np.ndarray | None
    s: np.ndarray | None
    vt: np.ndarray | None
    residual: np.ndarray | None
    scale: np.ndarray | None

    @property
    def consistent(self):
        """Per system: A x = b holds to round-off (redundant rows that agree), (N,) bool."""
        return (self.residual <= CONSISTENCY_RTOL * self.scale) | (self.scale == 0.0)

    @property
    def null(self):
        """Orthonormal null-space bases (N, n_x, n_x - rank) (one rank along the batch).

        Raises:
            ClosedLoopError: the rank changes within the batch.
        """
        n, n_x = self.x.shape
        if self.vt is None:
            return np.zeros((n, n_x, 0))
        if np.any(self.rank != self.rank[0]):
            raise ClosedLoopError(f"the rank changes along the samples: "
                                  f"{sorted(set(self.rank.tolist()))}")
        return np.swapaxes(self.vt[:, self.rank[0]:], 1, 2)


def min_norm(a, b, *, rtol=RANK_RTOL, rank_needed=True, lu=True):
    """The one minimum-norm step: x = A^+ b for N systems (N, m, n_x), (N, m), by SVD.

    The rank is decided per system (singular values above `rtol` times the largest) and x
    uses each system's own rank: redundant rows and rank deficiency are legal. A square
    system of full rank in every sample (its only solution is the minimum-norm one) is
    solved by LU (unless ``lu=False``), with the singular values alone for the rank; with
    ``rank_needed=False`` (a Newton step) not even those. One system is a batch of 1.
    """
    n, rows, cols = a.shape
    if rows == 0 or cols == 0:  # no rows or no unknowns: x = 0
        vt = np.broadcast_to(np.eye(cols), (n, cols, cols))
        zero = np.zeros(n)
        return MinNorm(np.zeros((n, cols)), np.zeros(n, dtype=int), np.zeros((n, 0)), vt,
                       zero, np.linalg.norm(b, axis=1) if rows else zero)
    if rows == cols and lu:
        try:
            x = np.linalg.solve(a, b[..., None])[..., 0]
        except np.linalg.LinAlgError:
            x = None
        if x is not None and not rank_needed:
            return MinNorm(x, None, None, None, None, None)
        if x is not None:
            s = np.linalg.svd(a, compute_uv=False)
            rank = np.sum(s > rtol * s[:, :1], axis=1)
            if np.all(rank == cols):
                return MinNorm(x, rank, s, None, *_residual_scale(a, b, x, s))
    u, s, vt = np.linalg.svd(a)
    rank = np.sum(s > rtol * s[:, :1], axis=1)
    keep = np.arange(s.shape[1])[None] < rank[:, None]
    inv = np.where(keep, 1.0 / np.where(keep, s, 1.0), 0.0)
    coef = np.einsum("nri,nr->ni", u[:, :, :s.shape[1]], b) * inv
    x = np.einsum("nij,ni->nj", vt[:, :s.shape[1]], coef)
    return MinNorm(x, rank, s, vt, *_residual_scale(a, b, x, s))


def _residual_scale(a, b, x, s):
    residual = np.linalg.norm(np.einsum("nij,nj->ni", a, x) - b, axis=1)
    return residual, np.maximum(np.linalg.norm(b, axis=1), s[:, 0] * np.linalg.norm(x, axis=1))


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
