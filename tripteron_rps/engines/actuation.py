"""The two papers' engines after kinematics: passive rates and the [S  J_c^T] solve.

From the closure Jacobian J_c (m, nv) of `engines.closed_loop.ClosureSet` and the tree's
inverse dynamics M qdd + h:

* `complete_rates`: the passive velocities and accelerations from J_c qd = 0 and
  J_c qdd + drift = 0 with the actuated rates given;
* `solve_actuation`: the least-squares solve of [S  J_c^T] [tau; lambda] = M qdd + h with rank,
  condition number and null space (`ActuationReport`), by LU when square and regular, else by
  the one minimum-norm step (`tripteron_rps.closed_loop.min_norm`);
* `shift_moment`: a wrench's moment moved to another point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import closed_loop as core
from ..solvers import solve_small as _solve
from .closed_loop import ClosureError


def complete_rates(jac, active, passive, rate_active, bias=None):
    """Tree rates x with x[active] given and J_c x + bias = 0 for the passive part.

    Velocity: ``complete_rates(J_c, a, p, qd_a)``; acceleration:
    ``complete_rates(J_c, a, p, qdd_a, bias=drift)``. Works on one sample or on a batch (a
    leading sample axis on `jac`, `rate_active` and `bias`): square passive blocks by LU, the
    original Tripteron's tall, consistent, full-column-rank blocks by the normal equations
    (cond ~20).

    Args:
        jac: J_c, shape ([N,] m, nv).
        active, passive: Index arrays partitioning range(nv).
        rate_active: shape ([N,] len(active)).
        bias: shape ([N,] m) or None (zero).

    Returns:
        shape ([N,] nv).
    """
    rate_active = np.asarray(rate_active, dtype=float)
    if jac.ndim == 2:
        x = np.zeros(jac.shape[1])
        x[active] = rate_active
        rhs = jac[:, active] @ rate_active
        if bias is not None:
            rhs = rhs + bias
        x[passive] = _solve(jac[:, passive], -rhs)
        return x
    jp = jac[:, :, passive]
    rhs = np.einsum("nmv,nv->nm", jac[:, :, active], rate_active)
    if bias is not None:
        rhs = rhs + bias
    if jp.shape[1] != jp.shape[2]:
        rhs, jp = np.einsum("nmp,nm->np", jp, rhs), np.einsum("nmp,nmq->npq", jp, jp)
    x = np.zeros((jac.shape[0], jac.shape[2]))
    x[:, active] = rate_active
    x[:, passive] = -np.linalg.solve(jp, rhs[..., None])[..., 0]
    return x



@dataclass
class ActuationReport:
    """Least-squares report of A x = b, A = [S  J_c^T], b = M qdd + h (per sample if batched).

    Attributes:
        rank: Numerical rank (singular values above ``rank_rtol * s_max``), int or (N,).
        cond: s_max / s_min over the retained singular values, float or (N,).
        residual: |A x - b| [N or N m], float or (N,).
        singular_values: shape ([N,] min(nv, n_x)).
        nullspace: Orthonormal basis of the null space of A, shape ([N,] n_x, n_x - rank)
            (the over-constrained Tripteron: 3 self-stress directions).
    """

    rank: object
    cond: object
    residual: object
    singular_values: np.ndarray
    nullspace: np.ndarray



def solve_actuation(selection, jac, tau_tree, rank_rtol=1e-10):
    """Minimum-norm least-squares solve of S tau + J_c^T lambda = M qdd + h.

    Works on one sample or on a batch (a leading sample axis on `jac` and `tau_tree`).

    Args:
        selection: S, shape (nv, n_act): column j maps actuator j into the tree coordinates.
        jac: J_c, shape ([N,] m, nv).
        tau_tree: M qdd + h from the tree's inverse dynamics (`rnea`), shape ([N,] nv).
        rank_rtol: Relative singular-value threshold of the rank [-].

    Returns:
        (tau ([N,] n_act), lam ([N,] m), ActuationReport). A square full-rank A is solved by
        LU; otherwise (the over-constrained Tripteron) the minimum-norm solution comes from
        the SVD and `nullspace` spans the rest (its dimension must not change along a batch).

    Raises:
        ClosureError: the null-space dimension changes within the batch.
    """
    batch = jac.ndim == 3
    jac = jac if batch else jac[None]
    b = (tau_tree if batch else tau_tree[None])[..., None]
    n, nv, n_act = jac.shape[0], jac.shape[2], selection.shape[1]
    a = np.concatenate([np.broadcast_to(selection, (n, nv, n_act)), jac.transpose(0, 2, 1)], 2)
    n_x = a.shape[2]

    def rank_cond(s):
        rank = np.sum(s > rank_rtol * s[:, :1], axis=1)
        return rank, s[:, 0] / s[np.arange(n), np.maximum(rank, 1) - 1]

    full = False
    if nv == n_x:  # square: singular values only, LU if full rank
        s = np.linalg.svd(a, compute_uv=False)
        rank, cond = rank_cond(s)
        full = bool(np.all(rank == n_x))
    if full:
        x = np.linalg.solve(a, b)[..., 0]
        null = np.zeros((n, n_x, 0))
    else:  # the one minimum-norm step (one full SVD: rank, solution, null space)
        try:
            sol = core.min_norm(a, b[..., 0], rtol=rank_rtol, lu=False)
        except core.ClosedLoopError as exc:
            raise ClosureError(f"rank of [S J_c^T]: {exc}") from None
        s, x, null = sol.s, sol.x, sol.null.copy()
        rank, cond = rank_cond(s)
    residual = np.linalg.norm((a @ x[..., None] - b)[..., 0], axis=1)
    if batch:
        report = ActuationReport(rank, cond, residual, s, null)
        return x[:, :n_act], x[:, n_act:], report
    report = ActuationReport(int(rank[0]), float(cond[0]), float(residual[0]), s[0], null[0])
    return x[0, :n_act], x[0, n_act:], report



def shift_moment(force, moment, from_point, to_point):
    """Moment about `to_point` of a wrench (force, moment about `from_point`), shape (..., 3).

    m_to = m_from + (from_point - to_point) x force.
    """
    return moment + np.cross(np.asarray(from_point) - np.asarray(to_point), force)
