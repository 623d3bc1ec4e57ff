"""Engine-independent closed-loop kinematics and inverse dynamics (numpy only).

An engine models a parallel mechanism as a kinematic tree (nq, nv coordinates) plus loop
closures (`Closure`). Each closure joins a frame C_A fixed on the first-named body A to a frame
C_B fixed on the second-named body B; the two coincide in an assembled configuration. The
engine supplies, per closure and per frame, the world pose, the frame Jacobian and the
velocity-product acceleration, stacked over the closures; this module turns them into

* constraint residuals, Jacobian J_c (m, nv) and drift J_c' qd (m,) (`ClosureSet`), so that the
  loop closures read c(q) = 0, J_c qd = 0, J_c qdd + drift = 0;
* a Newton solve of c(q) = 0 for the passive coordinates, the actuated ones held fixed
  (`newton_passive`);
* the wrench of each closure from its multipliers (`closure_wrench_batch`).

The passive rates and the [S  J_c^T] solve are in `engines.actuation`.

Closure kinds and rows (world axes; u_A, w_B unit vectors of C_A and C_B):

============  ======================================================  ==========================
kind          constraint rows                                         transmits (A on B)
============  ======================================================  ==========================
``point``     p_B - p_A (3)                                           force (spherical joint)
``universal`` p_B - p_A, x_A . y_B (first axis x of C_A, second y     force, moment along
              of C_B)                                                 x_A x y_B
``revolute``  p_B - p_A, x_A . z_B, y_A . z_B (axis z of both)        force, moment normal to z
``weld``      p_B - p_A, y_A . z_B, z_A . x_B, x_A . y_B              force, moment
============  ======================================================  ==========================

An angular row g = u_A . w_B has the velocity row g' = m . (omega_B - omega_A) with
m = w_B x u_A, so its multiplier lambda_r is a moment lambda_r m applied to B (and -lambda_r m
to A). The point rows' multiplier is the force on B at p_B (and its opposite on A at p_A).
Hence `closure_wrench_batch` returns the wrench of A on B at the joint centre, the convention of
docs/columns.md when A is the first-named body.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import closed_loop as core
from ..solvers import solve_small

#: Number of angular rows of each closure kind (all kinds have 3 point rows first).
ANGULAR_ROWS = {"point": 0, "universal": 1, "revolute": 2, "weld": 3}
# Angular rows as (axis index of u in C_A, axis index of w in C_B).
_PAIRS = {"point": (), "universal": ((0, 1),), "revolute": ((0, 2), (1, 2)),
          "weld": ((1, 2), (2, 0), (0, 1))}


class ClosureError(RuntimeError):
    """Newton did not close the loops, or the passive Jacobian is rank deficient."""


@dataclass(frozen=True)
class Closure:
    """A loop-closure joint between frame C_A on body A and frame C_B on body B.

    Attributes:
        name: Column prefix of the joint, e.g. ``"le_x"`` or ``"sp_2"``.
        kind: ``"point"``, ``"universal"``, ``"revolute"`` or ``"weld"`` (module table).
        body_a: First-named body (URDF link name); the wrench is the one A exerts on B.
        body_b: Second-named body.
        pos_a: Origin of C_A (the joint centre) in body A's frame [m], shape (3,).
        rot_a: Axes of C_A in body A's frame (columns), shape (3, 3).
        pos_b: Origin of C_B in body B's frame [m], shape (3,).
        rot_b: Axes of C_B in body B's frame, shape (3, 3).
    """

    name: str
    kind: str
    body_a: str
    body_b: str
    pos_a: np.ndarray
    rot_a: np.ndarray
    pos_b: np.ndarray
    rot_b: np.ndarray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self):
        if self.kind not in ANGULAR_ROWS:
            raise ValueError(f"closure {self.name}: unknown kind {self.kind!r}")

    @property
    def n_rows(self):
        """Number of constraint rows (3 point rows + the angular rows)."""
        return 3 + ANGULAR_ROWS[self.kind]


_solve = solve_small


class ClosureSet:
    """Closure residuals, Jacobian and drift for a fixed list of closures.

    The rows of the module table on the stacked frame data, with few numpy calls (the engines'
    per-sample hot path: numpy costs ~1 us per call on 3-vectors, so the angular rows' 3-vector
    algebra is done on Python floats; tests/reference/closure_rows.py has the same rows frame by
    frame). Shapes: k closures, frame arrays ``pos (k, 3)``, ``rot (k, 3, 3)``,
    ``jac (k, 6, nv)``, ``drift (k, 6)`` for C_A and C_B.
    """

    def __init__(self, closures):
        self.closures = list(closures)
        starts = np.cumsum([0] + [c.n_rows for c in self.closures])
        self.n_rows = int(starts[-1])
        self.point_rows = np.concatenate([np.arange(s, s + 3) for s in starts[:-1]])
        self.pairs = [(n, i, j) for n, c in enumerate(self.closures) for i, j in _PAIRS[c.kind]]
        self.pair_closure = np.array([p[0] for p in self.pairs], dtype=int)
        self.angular_rows = np.array([starts[n] + 3 + r for n, c in enumerate(self.closures)
                                      for r in range(ANGULAR_ROWS[c.kind])], dtype=int)
        self._stacked_indices(starts)

    def _stacked_indices(self, starts):
        """Gather indices and constant matrices of `stacked_rows` (fixed per closure list).

        Frame f's rotation element (r, c) is ``rot.reshape(-1)[9 f + 3 r + c]``. The products
        ``flat[_left] * flat[_right]`` (9 P) are, per angular row p (u_A column i of C_A, w_B
        column j of C_B), u_r w_r (3 P), then w[1 2 0] u[2 0 1] and w[2 0 1] u[1 2 0] (3 P
        each). ``_rows`` (m + 3 P, 6 k + 9 P) maps [frame origins (6 k); products] to
        [c in row order (m); m = w x u (3 P)] (entries 0 and +-1: exact on the point rows).
        ``_coef`` (m, 6 k) maps the stacked frame-Jacobian differences J_B - J_A to J_c:
        identity on the point rows, m^T on each angular row (filled per call at ``_m_slots``).
        """
        k, n_p = len(self.closures), len(self.pairs)
        rows3 = 3 * np.arange(3)
        u = np.array([9 * n + rows3 + i for n, i, _ in self.pairs], dtype=int).reshape(-1, 3)
        w = np.array([9 * (k + n) + rows3 + j for n, _, j in self.pairs],
                     dtype=int).reshape(-1, 3)
        c1, c2 = [1, 2, 0], [2, 0, 1]
        self._left = np.concatenate([u.ravel(), w[:, c1].ravel(), w[:, c2].ravel()])
        self._right = np.concatenate([w.ravel(), u[:, c2].ravel(), u[:, c1].ravel()])
        rows = np.zeros((self.n_rows + 3 * n_p, 6 * k + 9 * n_p))
        for n, s in enumerate(starts[:-1]):
            for x in range(3):
                rows[s + x, 3 * (k + n) + x], rows[s + x, 3 * n + x] = 1.0, -1.0
        for p, row in enumerate(self.angular_rows):
            rows[row, 6 * k + 3 * p + np.arange(3)] = 1.0
            for x in range(3):
                rows[self.n_rows + 3 * p + x, 6 * k + 3 * n_p + 3 * p + x] = 1.0
                rows[self.n_rows + 3 * p + x, 6 * k + 6 * n_p + 3 * p + x] = -1.0
        self._rows, self._rows_c = rows, rows[:self.n_rows].copy()
        self._v = np.zeros(6 * k + 9 * n_p)
        self._v_pos, self._v_prod = self._v[:6 * k], self._v[6 * k:]
        self._coef = np.zeros((self.n_rows, 6 * k))
        for n, s in enumerate(starts[:-1]):
            self._coef[s + np.arange(3), 6 * n + np.arange(3)] = 1.0
        self._coef_flat = self._coef.reshape(-1)  # a view
        self._m_slots = np.array([[self.angular_rows[p] * 6 * k + 6 * n + 3 + x for x in range(3)]
                                  for p, (n, _, _) in enumerate(self.pairs)],
                                 dtype=int).reshape(-1)

    def _origins_products(self, pos, rot):
        """[frame origins (6 k); products (9 P)], in a reused buffer.

        (np.dot rather than `@` on it and elsewhere here: ~0.6 us less per small product.)
        """
        self._v_pos[:] = pos.reshape(-1)
        flat = rot.reshape(-1)
        np.multiply(flat[self._left], flat[self._right], out=self._v_prod)
        return self._v

    def stacked_residual(self, pos, rot):
        """Closure residual c (m,) from the stacked frames (`stacked_rows` without J_c)."""
        if not self.pairs:
            k = len(self.closures)
            return (pos[k:] - pos[:k]).reshape(-1)
        return np.dot(self._rows_c, self._origins_products(pos, rot))

    def stacked_rows(self, pos, rot, jac):
        """(c (m,), J_c (m, nv)) from the stacked frames, C_A frames first, then C_B.

        The engines' per-iterate hot path: a fixed, small number of numpy calls.

        Args:
            pos: Frame origins in world [m], shape (2k, 3).
            rot: Frame axes in world (columns), shape (2k, 3, 3); unused (may be None) when
                every closure is a point.
            jac: Frame Jacobians [lin; ang] (LOCAL_WORLD_ALIGNED), shape (2k, 6, nv).
        """
        k = len(self.closures)
        nv = jac.shape[2]
        djac = (jac[k:] - jac[:k]).reshape(6 * k, nv)
        if not self.pairs:  # point closures only: rows are consecutive
            return (pos[k:] - pos[:k]).reshape(-1), djac.reshape(k, 6, nv)[:, :3].reshape(-1, nv)
        z = np.dot(self._rows, self._origins_products(pos, rot))
        self._coef_flat[self._m_slots] = z[self.n_rows:]
        return z[:self.n_rows], np.dot(self._coef, djac)

    def batch_residual(self, pos, rot):
        """`stacked_residual` over N samples: pos (N, 2k, 3), rot (N, 2k, 3, 3) -> (N, m)."""
        n, k = pos.shape[0], len(self.closures)
        if not self.pairs:
            return (pos[:, k:] - pos[:, :k]).reshape(n, -1)
        # einsum, not `@`: a 2-D product this size would go to multithreaded OpenBLAS, 10-100
        # times slower when the other core is busy
        return np.einsum("nj,ij->ni", self._batch_products(pos, rot), self._rows_c)

    def batch_rows(self, pos, rot, jac):
        """`stacked_rows` over N samples: jac (N, 2k, 6, nv) -> (c (N, m), J_c (N, m, nv))."""
        n, k, nv = pos.shape[0], len(self.closures), jac.shape[3]
        djac = jac[:, k:] - jac[:, :k]  # (N, k, 6, nv)
        if not self.pairs:
            return (pos[:, k:] - pos[:, :k]).reshape(n, -1), djac[:, :, :3].reshape(n, -1, nv)
        z = np.einsum("nj,ij->ni", self._batch_products(pos, rot), self._rows)  # see above
        m = z[:, self.n_rows:].reshape(n, -1, 3)
        out = np.empty((n, self.n_rows, nv))
        out[:, self.point_rows] = djac[:, :, :3].reshape(n, -1, nv)
        out[:, self.angular_rows] = np.einsum("npi,npiv->npv", m,
                                              djac[:, self.pair_closure, 3:])
        return z[:, :self.n_rows], out

    def _batch_products(self, pos, rot):
        flat = rot.reshape(rot.shape[0], -1)
        return np.concatenate([pos.reshape(pos.shape[0], -1),
                               flat[:, self._left] * flat[:, self._right]], axis=1)

    def _uw(self, rot_a, rot_b):
        """Per angular row: (u_A, w_B) as float tuples."""
        ra, rb = rot_a.tolist(), rot_b.tolist()
        return [((ra[n][0][i], ra[n][1][i], ra[n][2][i]), (rb[n][0][j], rb[n][1][j], rb[n][2][j]))
                for n, i, j in self.pairs]

    def drift_batch(self, rot_a, drift_a, om_a, rot_b, drift_b, om_b):
        """`drift` over N samples, with the frames' angular velocities given.

        Args:
            rot_a, rot_b: shape (N, k, 3, 3).
            drift_a, drift_b: jac' qd of the frames, shape (N, k, 6).
            om_a, om_b: Angular velocities of the frames (world) [rad/s], shape (N, k, 3).

        Returns:
            shape (N, m).
        """
        n = rot_a.shape[0]
        out = np.empty((n, self.n_rows))
        ddrift = drift_b - drift_a
        out[:, self.point_rows] = ddrift[:, :, :3].reshape(n, -1)
        if self.pairs:
            c = self.pair_closure
            iu = np.array([p[1] for p in self.pairs])
            iw = np.array([p[2] for p in self.pairs])
            u = rot_a.transpose(0, 1, 3, 2)[:, c, iu]  # columns as rows: (N, P, 3)
            w = rot_b.transpose(0, 1, 3, 2)[:, c, iw]
            oa, ob = om_a[:, c], om_b[:, c]
            m = np.cross(w, u)
            m_dot = np.cross(np.cross(ob, w), u) + np.cross(w, np.cross(oa, u))
            out[:, self.angular_rows] = (np.einsum("npi,npi->np", m, ddrift[:, c, 3:])
                                         + np.einsum("npi,npi->np", m_dot, ob - oa))
        return out


def closure_wrench_batch(closures, rot_a, rot_b, lam):
    """Wrench each closure's body A exerts on body B, over a batch of samples.

    Args:
        closures: The closures (k of them).
        rot_a, rot_b: Axes of C_A and C_B in world, shape (N, k, 3, 3).
        lam: Multipliers, shape (N, m).

    Returns:
        shape (N, k, 6): wrench of A on B, world axes, about the joint centre [N, N m].
    """
    out = np.zeros((lam.shape[0], len(closures), 6))
    k = 0
    for n, cl in enumerate(closures):
        out[:, n, :3] = lam[:, k:k + 3]
        for r, (i, j) in enumerate(_PAIRS[cl.kind]):
            m = np.cross(rot_b[:, n, :, j], rot_a[:, n, :, i])
            out[:, n, 3:] += lam[:, k + 3 + r, None] * m
        k += cl.n_rows
    return out


@dataclass
class NewtonResult:
    """Outcome of `newton_passive`: q, max |c|, iterations, and (c, J) at q."""

    q: np.ndarray
    residual_max: float
    iterations: int
    res: np.ndarray
    jac: np.ndarray


def newton_passive(evaluate, q0, passive, *, integrate=None, tol=1e-13, max_iter=50,
                   max_step=0.5):
    """The one Newton (`tripteron_rps.closed_loop.newton`) on one configuration.

    The two papers' passive blocks are square and regular (the over-constrained Tripteron's
    tall and of full column rank), so each step solves J_c[:, passive] dv_p = -c by
    `solve_small` (LU, or the normal equations of a tall block) instead of the SVD; steps
    are clipped to `max_step` (norm).

    Args:
        evaluate: ``evaluate(q) -> (c (m,), J_c (m, nv))`` at configuration q.
        q0: Start (warm start or assembled guess), shape (nq,).
        passive: Indices of the passive velocity coordinates, shape (n_p,).
        integrate: ``integrate(q, dv) -> q`` (default ``q + dv``, for nq == nv).
        tol: Convergence on max |c| [m or -].
        max_iter: Iteration limit.
        max_step: Largest step norm [rad or m].

    Returns:
        NewtonResult; its `res`, `jac` are evaluated at the returned q.

    Raises:
        ClosureError: no convergence within `max_iter` iterations.
    """
    def batch(q, _which):  # a batch of 1
        c, j = evaluate(q[0])
        return c[None], j[None]

    step = None if integrate is None else (lambda q, dv: integrate(q[0], dv[0])[None])
    r = core.newton(batch, np.asarray(q0, dtype=float)[None], passive, tol=tol,
                    max_iter=max_iter, max_step=max_step, integrate=step, stall=max_iter,
                    solve=lambda a, b: _solve(a[0], b[0])[None])
    result = NewtonResult(r.q[0], float(r.residual_max[0]), int(r.iterations[0]), r.res[0],
                          r.jac[0])
    if not result.residual_max <= tol:
        raise ClosureError(f"loop closure did not converge: max |c| = "
                           f"{result.residual_max:.3g} after {max_iter} Newton steps")
    return result


