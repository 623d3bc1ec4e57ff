"""The one closed-loop core for any mechanism of section 9 (numpy only, batched).

Every function works over a leading sample axis (one sample is a batch of 1) with a fixed
number of numpy calls, so an engine's per-sample cost is its own kinematics, not Python
overhead. An engine supplies, per closure, the world pose and frame Jacobian of C_A and C_B
(rows [linear velocity of the frame origin; angular velocity], world axes) and their
classical accelerations at qdd = 0, as stacked arrays: N samples, k closures, n coordinates,
``pos (N, k, 3)``, ``rot (N, k, 3, 3)`` (axes as columns), ``jac (N, k, 6, n)``,
``acc (N, k, 6)``, for C_A and for C_B. This module turns them into loop-closure rows and
solves the rest:

* closure residual c(q), velocity rows J (c' = J qd) and drift (c'' = J qdd + drift), by kind
  (world axes; R_A, R_B the frame axes, x/y/z their columns, omega, alpha angular velocity and
  acceleration):

  ============  ==========================================  ==============================
  kind          residual                                    velocity rows (A on B: lambda)
  ============  ==========================================  ==============================
  ``3d``        p_B - p_A                                   v_B - v_A (force on B at p_B)
  ``6d``        p_B - p_A, R_A log(R_A^T R_B)               v_B - v_A, omega_B - omega_A
  ``revolute``  p_B - p_A, rotation vector from z_A to      v_B - v_A, x_A, y_A . (omega_B
                z_B (x_A, y_A components)                   - omega_A)
  ``universal`` p_B - p_A, x_A . y_B                        v_B - v_A, (y_B x x_A) .
                                                            (omega_B - omega_A)
  ============  ==========================================  ==============================

  The angular residuals are rotation vectors (log map), zero only when the frames agree:
  the dot products y_A.z_B, z_A.x_B, x_A.y_B also vanish at the three half-turn flips.
* the one rank-robust minimum-norm step (`solvers.min_norm`, SVD per sample), used by the
  one Newton (`newton`, with its continuation predictor `extrapolate`), the rates (`rates`)
  and the force solve (`solve_forces`: [S J^T][tau; lambda] = M qdd + h, with a consistency
  gate, the uniqueness of tau and the indeterminate multipliers);
* idle directions (null space of the passive block with the actuators locked) and one
  singularity measure (the passive block's smallest singular value over its largest).

Errors name the first bad sample: `ClosedLoopError` (message, sample index in ``.args[1]``).
The per-sample forms of these formulas are kept in tests/reference/closed_loop_per_sample.py as an
independent reference (tests/test_closed_loop_batch.py).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .geometry.spatial import jlog_inv, rotvec, skew, z_to_w  # noqa: F401  (rotvec re-exported)
from .solvers import (  # noqa: F401  (re-exported: the core's linear algebra)
    CONSISTENCY_RTOL,
    RANK_RTOL,
    ClosedLoopError,
    MinNorm,
    min_norm,
    solve_small,
)

#: Rows per closure kind.
ROWS = {"3d": 3, "6d": 6, "revolute": 5, "universal": 4}
#: Singularity: the passive block's s_min / s_max below this is a singular pose [-].
SINGULAR_RTOL = 1e-7


def cross(a, b):
    """Cross product over the last axis (np.cross is slow on small arrays)."""
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def closure_rows(kinds, pa, ra, ja, pb, rb, jb, *, velocity_rows=False):
    """Residuals c (N, m) and rows J (N, m, n) of every closure (module table), stacked.

    For ``6d`` J is the exact derivative of c: d/dt (R_A r) = omega_A x R_A r + R_A
    Jr^-1(r) R_B^T (om_B - om_A); for the other kinds J is the velocity row (dc/dq where the
    closure holds).

    With ``velocity_rows`` a 6d closure's J is its velocity rows [v_B - v_A; omega_B -
    omega_A], as every other kind's: dc/dq where the closure holds (c = 0), a cheaper
    Jacobian for Newton's intermediate steps (the root and the rates are unchanged).
    """
    dj = jb - ja
    six = [i for i, kind in enumerate(kinds) if kind == "6d"]
    if six:  # every weld at once (the log map is the costly part)
        r_a, r_b = ra[:, six], rb[:, six]
        r = rotvec(np.swapaxes(r_a, -1, -2) @ r_b)
        ang = np.einsum("nkij,nkj->nki", r_a, r)
        if not velocity_rows:
            jang = (r_a @ jlog_inv(r) @ np.swapaxes(r_b, -1, -2) @ dj[:, six, 3:]
                    - skew(ang) @ ja[:, six, 3:])
    cs, js = [], []
    for i, kind in enumerate(kinds):
        cs.append(pb[:, i] - pa[:, i])
        js.append(dj[:, i, :3])
        r_a, r_b, dw = ra[:, i], rb[:, i], dj[:, i, 3:]
        if kind == "6d":
            w = six.index(i)
            cs.append(ang[:, w])
            js.append(dw if velocity_rows else jang[:, w])
        elif kind == "revolute":
            cs.append(z_to_w(np.einsum("nji,nj->ni", r_a, r_b[:, :, 2])))
            js.append(np.swapaxes(r_a[:, :, :2], -1, -2) @ dw)
        elif kind == "universal":
            cs.append(np.einsum("ni,ni->n", r_a[:, :, 0], r_b[:, :, 1])[:, None])
            js.append(cross(r_b[:, :, 1], r_a[:, :, 0])[:, None] @ dw)
    if not kinds:  # no closure: no rows
        return np.zeros((len(ja), 0)), np.zeros((len(ja), 0, ja.shape[-1]))
    return np.concatenate(cs, axis=1), np.concatenate(js, axis=1)


def closure_drift(kinds, ra, ja, aa, rb, jb, ab, qd):
    """Drift (N, m) of every closure's velocity rows: d/dt (J qd) = J qdd + drift.

    From the classical accelerations at qdd = 0 (``aa``, ``ab``); the velocity rows are the
    module table's (``6d``: V_B - V_A, equal to `closure_rows`' exact Jacobian where the
    closure holds). Revolute: d/dt (u . (om_B - om_A)) = u . dw + (om_A x u) . (om_B -
    om_A); universal: m = y_B x x_A, m' = (om_B x y_B) x x_A + y_B x (om_A x x_A).
    """
    out = []
    om_a = np.einsum("nkij,nj->nki", ja[:, :, 3:], qd)
    om_b = np.einsum("nkij,nj->nki", jb[:, :, 3:], qd)
    for i, kind in enumerate(kinds):
        out.append(ab[:, i, :3] - aa[:, i, :3])
        dw = ab[:, i, 3:] - aa[:, i, 3:]
        oa, ob = om_a[:, i], om_b[:, i]
        if kind == "6d":
            out.append(dw)
        elif kind == "revolute":
            u = np.swapaxes(ra[:, i, :, :2], -1, -2)  # (N, 2, 3)
            out.append(np.einsum("npi,ni->np", u, dw)
                       + np.einsum("npi,ni->np", cross(oa[:, None], u), ob - oa))
        elif kind == "universal":
            x_a, y_b = ra[:, i, :, 0], rb[:, i, :, 1]
            m_dot = cross(cross(ob, y_b), x_a) + cross(y_b, cross(oa, x_a))
            out.append((np.einsum("ni,ni->n", cross(y_b, x_a), dw)
                        + np.einsum("ni,ni->n", m_dot, ob - oa))[:, None])
    return np.concatenate(out, axis=1) if out else np.zeros((len(qd), 0))


def loop_wrenches(kinds, ra, rb, lam):
    """Loop wrenches (N, k, 6), A on B about C_B's origin, from the multipliers (N, m).

    The multiplier lambda of the velocity rows J = [rows of (V_B - V_A)] is the generalized
    force J^T lambda: a wrench W lambda on B at C_B and its opposite on A (coincident
    origins), W = [I 0; 0 the angular rows' axes].
    """
    n = lam.shape[0]
    out = np.zeros((n, len(kinds), 6))
    start = 0
    for i, kind in enumerate(kinds):
        lk = lam[:, start:start + ROWS[kind]]
        start += ROWS[kind]
        out[:, i, :3] = lk[:, :3]
        if kind == "6d":
            out[:, i, 3:] = lk[:, 3:]
        elif kind == "revolute":
            out[:, i, 3:] = np.einsum("nij,nj->ni", ra[:, i, :, :2], lk[:, 3:])
        elif kind == "universal":
            out[:, i, 3:] = cross(rb[:, i, :, 1], ra[:, i, :, 0]) * lk[:, 3:]
    return out


def rates(jac, active, free, rate_active, bias=None, *, full_rank=False, lu=True):
    """Rates x (N, n) with x[:, active] given and J x + bias = 0 (min-norm over `free`).

    Velocity: ``rates(J, a, p, qd_a)``; acceleration: ``rates(J, a, p, qdd_a, bias=drift)``.

    ``full_rank=True``: the caller has checked that the free block has full column rank in
    every sample (e.g. by the singularity measure), so its rank is not decided again (a
    square block is then solved by LU, unless ``lu=False``: the SVD).

    Raises:
        ClosedLoopError: (message, sample index in ``.args[1]``) at the first sample whose
            rows disagree (no consistent solution) or whose free block has a null space
            (the motion is not determined by the actuators).
    """
    n = jac.shape[0]
    x = np.zeros((n, jac.shape[2]))
    x[:, active] = rate_active
    rhs = -np.einsum("nmi,ni->nm", jac[:, :, active], rate_active)
    if bias is not None:
        rhs = rhs - bias
    sol = min_norm(jac[:, :, free], rhs, rank_needed=not full_rank, lu=lu)
    rank, residual, scale = sol.rank, sol.residual, sol.scale
    if residual is None:  # (LU, full rank known: consistent by construction)
        residual, scale = np.zeros(n), np.zeros(n)
    bad = np.flatnonzero(rank < len(free)) if rank is not None else np.zeros(0, dtype=int)
    if bad.size:
        raise ClosedLoopError(f"the passive motion is not determined: the passive block of the "
                              f"constraint Jacobian has rank {rank[bad[0]]} < {len(free)}",
                              int(bad[0]))
    bad = np.flatnonzero((residual > CONSISTENCY_RTOL * scale) & (scale != 0.0))
    if bad.size:
        i = int(bad[0])
        raise ClosedLoopError(f"the constraint rows disagree: residual {residual[i]:.3g} of "
                              f"scale {scale[i]:.3g}", i)
    x[:, free] = sol.x
    return x


def solve_forces(selection, jac, b, free=None):
    """Minimum-norm solve of S tau + J^T lambda = b over N samples (b = M qdd + h).

    `free`: the coordinates S does not select, given when the caller knows the passive
    block J[:, :, free] is square and regular in every sample (the fast path): then [S J^T]
    is regular, lambda = J_p^-T b[free] and tau = S^T (b - J^T lambda) by LU, with no gate to
    test (``null_lam`` empty, ``cond`` nan).

    Returns:
        (tau (N, n_act), lam (N, m), null_lam (N, m, k) or None when k differs between
        samples, cond (N,), rank (N,)).

    Raises:
        ClosedLoopError: (message, sample index) at the first sample where the system is
            inconsistent (residual above round-off relative to |b|: the actuators and
            constraints cannot balance the motion) or tau is not unique (dependent
            actuators).
    """
    n, n_act = jac.shape[0], selection.shape[1]
    if free is not None:
        lam = np.linalg.solve(np.swapaxes(jac[:, :, free], 1, 2), b[:, free, None])[..., 0] \
            if len(free) else np.zeros((n, 0))
        tau = np.einsum("ia,ni->na", selection, b - np.einsum("nmi,nm->ni", jac, lam))
        return (tau, lam, np.zeros((n, jac.shape[1], 0)), np.full(n, np.nan),
                np.full(n, n_act + jac.shape[1]))
    a = np.concatenate([np.broadcast_to(selection, (n,) + selection.shape),
                        np.swapaxes(jac, 1, 2)], axis=2)
    sol = min_norm(a, b)
    x, rank, s, vt, residual = sol.x, sol.rank, sol.s, sol.vt, sol.residual
    bad = np.flatnonzero(~sol.consistent)
    if bad.size:
        i = int(bad[0])
        raise ClosedLoopError(f"[S J^T] x = M qdd + h has no solution: residual "
                              f"{residual[i]:.3g} relative to |b| = "
                              f"{np.linalg.norm(b[i]):.3g} (the actuators cannot hold the "
                              "motion)", i)
    if vt is None:  # full rank everywhere: unique, no null space
        null = np.zeros((n, jac.shape[1], 0))
        cond = s[:, 0] / s[:, -1]
        return x[:, :n_act], x[:, n_act:], null, cond, rank
    for i in range(n) if np.any(rank != rank[0]) else ():  # per sample when ranks differ
        if np.abs(vt[i, rank[i]:, :n_act]).max(initial=0.0) > 1e-6:
            raise ClosedLoopError("the actuator forces are not unique: dependent actuators", i)
    null = None
    if np.all(rank == rank[0]):
        null = np.swapaxes(vt[:, rank[0]:], 1, 2)
        tau_null = null[:, :n_act]
        if tau_null.size and np.abs(tau_null).max() > 1e-6:
            i = int(np.argmax(np.abs(tau_null).max(axis=(1, 2))))
            raise ClosedLoopError("the actuator forces are not unique: dependent actuators", i)
        null = null[:, n_act:]
    cond = s[:, 0] / s[np.arange(n), np.maximum(rank, 1) - 1]
    return x[:, :n_act], x[:, n_act:], null, np.where(rank > 0, cond, np.inf), rank


class NewtonResult(NamedTuple):
    """Outcome of `newton` per problem: the best iterate and the rows there.

    Attributes:
        q: Best iterate (N, nq); residual_max: its max |c| (N,) (inf if never finite);
        res: c there (N, m); jac: J there (N, m, nv); iterations: its step count (N,).
    """

    q: np.ndarray
    residual_max: np.ndarray
    res: np.ndarray
    jac: np.ndarray
    iterations: np.ndarray


def newton(evaluate, q0, free, *, tol=1e-12, max_iter=60, max_step=0.5, integrate=None,
           lu=True, stall=15, solve=None):
    """The one Newton: c(q) = 0 over the coordinates `free`, for N independent problems.

    Each step is dq_free = -J[:, free]^+ c (`min_norm`: redundant rows and rank deficiency
    are legal; a square block by LU unless ``lu=False``), clipped to `max_step` in norm per
    problem far from the solution. A problem stops once its max |c| <= tol, or after `stall`
    steps without a new smallest residual (a stalled start); only the problems still moving
    are evaluated. One problem is a batch of 1.

    Args:
        evaluate: ``evaluate(q (B, nq), which (B,)) -> (c (B, m), J (B, m, nv))`` at the
            iterates of the problems ``which`` (indices into the N problems).
        q0: Starts, shape (N, nq).
        free: Indices of the velocity coordinates Newton moves.
        tol: Convergence on max |c| [m or rad].
        max_iter: Iteration limit.
        max_step: Largest step norm [rad or m].
        integrate: ``integrate(q (B, nq), dv (B, nv)) -> q`` on the configuration manifold
            (default q[:, free] += dv[:, free], for nq == nv).
        solve: ``solve(a (B, m, p), b (B, m)) -> x (B, p)`` replacing the minimum-norm step
            where the caller knows every passive block is square and regular or tall of
            full column rank (the special engines' `solvers.solve_small`), default
            `min_norm`.

    Returns:
        NewtonResult (the best iterate of each problem; where it did not converge its
        residual_max is above `tol`: the caller names the rows at fault from `res`).
    """
    q = np.array(q0, dtype=float)
    n = q.shape[0]
    best_q, best_err = q.copy(), np.full(n, np.inf)
    best_it = np.zeros(n, dtype=int)
    best_c = best_j = None
    todo = np.arange(n)
    for it in range(max_iter + 1):
        c, j = evaluate(q[todo], todo)
        if best_c is None:
            best_c = np.full((n,) + c.shape[1:], np.nan)
            best_j = np.full((n,) + j.shape[1:], np.nan)
        err = np.abs(c).max(axis=1) if c.shape[1] else np.zeros(todo.size)
        better = err < best_err[todo]
        if better.all():
            best_q[todo], best_err[todo], best_it[todo] = q[todo], err, it
            best_c[todo], best_j[todo] = c, j
        elif better.any():
            sel = todo[better]
            best_q[sel], best_err[sel], best_it[sel] = q[sel], err[better], it
            best_c[sel], best_j[sel] = c[better], j[better]
        keep = (err > tol) & (it - best_it[todo] <= stall)
        if it == max_iter or not keep.any():
            break
        if not keep.all():
            todo, c, j = todo[keep], c[keep], j[keep]
        step = -(min_norm(j[:, :, free], c, rank_needed=False, lu=lu).x if solve is None
                 else solve(j[:, :, free], c))
        norm = np.sqrt(np.einsum("ni,ni->n", step, step))
        step *= np.minimum(1.0, max_step / np.where(norm > 0, norm, 1.0))[:, None]
        if integrate is None:
            moved = q[todo]
            moved[:, free] += step
        else:
            dv = np.zeros((todo.size, j.shape[2]))
            dv[:, free] = step
            moved = integrate(q[todo], dv)
        q[todo] = moved
    return NewtonResult(best_q, best_err, best_c, best_j, best_it)


def extrapolate(t_known, q_known, t_new):
    """Lagrange extrapolation of the last (up to four) solutions to the times `t_new`.

    Args:
        t_known: Times of the solved samples (M,) [s]; q_known: their solutions (M, nq).
        t_new: Times to predict (B,) [s].

    Returns:
        shape (B, nq); error O(h^4) from four points.
    """
    idx = range(len(t_known) - 1, max(len(t_known) - 5, -1), -1)
    out = np.zeros((len(t_new), q_known.shape[1]))
    for j in idx:
        w = np.ones(len(t_new))
        for other in idx:
            if other != j:
                w *= (t_new - t_known[other]) / (t_known[j] - t_known[other])
        out += w[:, None] * q_known[j]
    return out


def singularity_measure(jac_passive, s=None):
    """The passive block's smallest singular value over its largest (0: singular or idle).

    One block (m, p) -> float, or a batch (N, m, p) -> (N,); `s`: its singular values if known.
    """
    batch = jac_passive.ndim == 3
    jp = jac_passive if batch else jac_passive[None]
    if jp.shape[2] == 0:  # no passive coordinate: nothing can become singular
        out = np.ones(len(jp))
    elif jp.shape[1] < jp.shape[2]:
        out = np.zeros(len(jp))
    else:
        s = np.linalg.svd(jp, compute_uv=False) if s is None else (s if batch else s[None])
        out = np.where(s[:, 0] > 0, s[:, -1] / np.where(s[:, 0] > 0, s[:, 0], 1.0), 0.0)
    return out if batch else float(out[0])


def idle_directions(jac_passive):
    """Null space of one passive block (motions with every actuator locked), (n_p, k)."""
    return min_norm(jac_passive[None], np.zeros((1, jac_passive.shape[0]))).null[0]


def moving_joints(direction, names, rtol=1e-6):
    """Names of the joints that move along a null-space direction (|component| > rtol max)."""
    mag = np.abs(direction)
    return [n for n, m in zip(names, mag, strict=True) if m > rtol * mag.max()]
