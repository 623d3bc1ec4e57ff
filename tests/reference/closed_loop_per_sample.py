"""Per-sample reference forms of the closed-loop core's formulas (tests only).

The library's core (`tripteron_rps.closed_loop`) is batched over a leading sample axis; this
module keeps the same equations written out for one sample with float arithmetic (its own
log map `log3`, its own SVD minimum-norm step), so tests/test_closed_loop_batch.py can
check the batched core against an independent evaluation of every formula. Equations as in
the core's module docstring.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from tripteron_rps.solvers import CONSISTENCY_RTOL, RANK_RTOL, ClosedLoopError


@dataclass
class MinNorm:
    """Minimum-norm solution of one system A x = b (`min_norm`)."""

    x: np.ndarray
    rank: int
    s: np.ndarray
    null: np.ndarray
    residual: float
    scale: float

    @property
    def consistent(self):
        return bool(self.residual <= CONSISTENCY_RTOL * self.scale)


def min_norm(a, b, rtol=RANK_RTOL):
    """x = A^+ b by SVD for one system, with rank, null space and residual."""
    if a.shape[0] == 0 or a.shape[1] == 0:
        return MinNorm(np.zeros(a.shape[1]), 0, np.zeros(0), np.eye(a.shape[1]), 0.0, 0.0)
    u, s, vt = np.linalg.svd(a)
    rank = int(np.sum(s > rtol * s[0]))
    x = vt[:rank].T @ ((u[:, :rank].T @ b) / s[:rank])
    residual = float(np.linalg.norm(a @ x - b))
    scale = max(float(np.linalg.norm(b)), float(s[0] * np.linalg.norm(x)))
    return MinNorm(x, rank, s, vt[rank:].T, residual, scale)

#: Rows per closure kind.
ROWS = {"3d": 3, "6d": 6, "revolute": 5, "universal": 4}
#: Singularity: the passive block's s_min / s_max below this is a singular pose [-].
SINGULAR_RTOL = 1e-7


class Frame(NamedTuple):
    """One closure frame at one sample (world axes; a named tuple: cheap to create).

    Attributes:
        rot: Frame axes in world (columns), shape (3, 3).
        pos: Frame origin [m], shape (3,).
        jac: Rows [v; omega] of the origin's velocity per unit qd, shape (6, n).
        acc: Classical acceleration [a; alpha] of the origin at qdd = 0, shape (6,) or None.
    """

    rot: np.ndarray
    pos: np.ndarray
    jac: np.ndarray
    acc: np.ndarray | None = None


_NEXT, _PREV = np.array([1, 2, 0]), np.array([2, 0, 1])


def cross(a, b):
    """Cross product a x b of 3-vectors, shape (..., 3) (np.cross costs ~20 us on small ones)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.ndim == b.ndim == 1:  # one pair: float arithmetic
        (a0, a1, a2), (b0, b1, b2) = a.tolist(), b.tolist()
        return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])
    return a[..., _NEXT] * b[..., _PREV] - a[..., _PREV] * b[..., _NEXT]


def _skew(v):
    x, y, z = v.tolist()
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _jlog_inv(r):
    """Inverse right Jacobian of SO(3) at rotation vector r: d log(R)/dt = J^-1 omega_local.

    J^-1 = I + K/2 + g(th) K^2, K = [r]x, K^2 = r r^T - th^2 I (float arithmetic: this runs
    per closure and Newton step).
    """
    x, y, z = r.tolist()
    th2 = x * x + y * y + z * z
    th = math.sqrt(th2)
    g = 1.0 / 12.0 if th < 1e-6 else \
        1.0 / th2 - (1.0 + math.cos(th)) / (2.0 * th * math.sin(th))
    d = 1.0 - g * th2
    return np.array([[d + g * x * x, g * x * y - 0.5 * z, g * x * z + 0.5 * y],
                     [g * x * y + 0.5 * z, d + g * y * y, g * y * z - 0.5 * x],
                     [g * x * z - 0.5 * y, g * y * z + 0.5 * x, d + g * z * z]])


def log3(rot):
    """Rotation vector r of a rotation matrix (|r| in [0, pi], exp([r]x) = rot)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rot.tolist()
    vx, vy, vz = 0.5 * (r21 - r12), 0.5 * (r02 - r20), 0.5 * (r10 - r01)
    s = math.sqrt(vx * vx + vy * vy + vz * vz)
    c = 0.5 * (r00 + r11 + r22 - 1.0)
    angle = math.atan2(s, c)
    if c > -0.99:  # away from the half turn: r = angle v / sin(angle) (-> v at angle -> 0)
        f = angle / s if s > 1e-300 else 1.0
        return np.array([vx * f, vy * f, vz * f])
    v = np.array([vx, vy, vz])
    b = 0.5 * (rot + rot.T) - c * np.eye(3)  # = (1 - c) a a^T for the unit axis a
    i = int(np.argmax(np.diag(b)))
    axis = b[:, i] / math.sqrt(b[i, i] * (1.0 - c))
    if axis @ v < 0:
        axis = -axis
    return angle * axis


def _z_to_w(w):
    """Rotation vector (x, y components) of the shortest rotation taking e_z to unit w."""
    axis = np.array([-w[1], w[0]])  # (e_z x w)_{x,y}
    s = math.hypot(axis[0], axis[1])
    angle = math.atan2(s, w[2])
    if s < 1e-12 and w[2] < 0.0:  # w = -e_z: a half turn about any normal axis (x here)
        return np.array([angle, 0.0])
    return axis * (angle / s if s > 1e-12 else 1.0)


def closure_rows(kind, fa, fb):
    """Residual c and rows J of one closure (module table).

    Returns:
        (c (rows,), J (rows, n)); for ``6d`` J is the exact derivative of c, for the other
        kinds J is the velocity row (equal to dc/dq where the closure holds).
    """
    dj = fb.jac - fa.jac
    c = [fb.pos - fa.pos]
    rows = [dj[:3]]
    if kind == "6d":
        r = log3(fa.rot.T @ fb.rot)
        c_ang = fa.rot @ r
        c.append(c_ang)  # d/dt (R_A r) = omega_A x R_A r + R_A Jr^-1(r) R_B^T (om_B - om_A)
        rows.append(fa.rot @ _jlog_inv(r) @ fb.rot.T @ dj[3:] - _skew(c_ang) @ fa.jac[3:])
    elif kind == "revolute":
        c.append(_z_to_w(fa.rot.T @ fb.rot[:, 2]))
        rows.append(fa.rot[:, :2].T @ dj[3:])
    elif kind == "universal":
        c.append([fa.rot[:, 0] @ fb.rot[:, 1]])
        rows.append(cross(fb.rot[:, 1], fa.rot[:, 0])[None] @ dj[3:])
    return np.concatenate(c), np.concatenate(rows)


_CONSTANT_MAPS = {"3d": np.eye(6, 3), "6d": np.eye(6)}
for _w in _CONSTANT_MAPS.values():
    _w.flags.writeable = False


def closure_drift(kind, fa, fb, qd):
    """Drift d of one closure's velocity rows: d/dt (J qd) = J qdd + d (needs `Frame.acc`).

    The velocity rows are the table's (``6d``: V_B - V_A, which equals `closure_rows`' exact
    Jacobian where the closure holds).
    """
    if kind in _CONSTANT_MAPS:  # 3d, 6d: the classical accelerations' difference
        return fb.acc[:ROWS[kind]] - fa.acc[:ROWS[kind]]
    d = [fb.acc[:3] - fa.acc[:3]]
    dw = fb.acc[3:] - fa.acc[3:]  # alpha_B - alpha_A at qdd = 0
    om_a, om_b = fa.jac[3:] @ qd, fb.jac[3:] @ qd
    if kind == "revolute":  # d/dt (u . (om_B - om_A)) = u . dw + (om_A x u) . (om_B - om_A)
        u = fa.rot[:, :2].T
        d.append(u @ dw + cross(om_a, u) @ (om_b - om_a))
    elif kind == "universal":  # m = y_B x x_A
        x_a, y_b = fa.rot[:, 0], fb.rot[:, 1]
        m_dot = cross(cross(om_b, y_b), x_a) + cross(y_b, cross(om_a, x_a))
        d.append([cross(y_b, x_a) @ dw + m_dot @ (om_b - om_a)])
    return np.concatenate(d)


def wrench_map(kind, fa, fb):
    """W (6, rows): the wrench of A's body on B's body, world, about C_B's origin, = W lambda.

    The multiplier lambda of the velocity rows J = [rows of (V_B - V_A)] is the generalized
    force J^T lambda: a wrench W lambda on B at C_B and its opposite on A (coincident origins).
    ``3d`` and ``6d`` maps are constant (shared read-only arrays).
    """
    if kind in _CONSTANT_MAPS:
        return _CONSTANT_MAPS[kind]
    w = np.zeros((6, ROWS[kind]))
    w[:3, :3] = np.eye(3)
    if kind == "revolute":
        w[3:, 3:] = fa.rot[:, :2]
    elif kind == "universal":
        w[3:, 3] = cross(fb.rot[:, 1], fa.rot[:, 0])
    return w


@dataclass
class NewtonResult:
    """Outcome of `newton`: q, max |c|, iterations, and (c, J) at q."""

    q: np.ndarray
    residual_max: float
    iterations: int
    res: np.ndarray
    jac: np.ndarray


def newton(evaluate, q0, free, *, tol=1e-12, max_iter=60, max_step=0.5, integrate=None,
           stall=15):
    """Solve c(q) = 0 over the coordinates `free` by minimum-norm Newton steps.

    Each step is dq_free = -J[:, free]^+ c (`min_norm`: redundant rows and rank deficiency
    are legal), clipped to `max_step` in norm far from the solution.

    Args:
        evaluate: ``evaluate(q) -> (c (m,), J (m, nv))``.
        q0: Start, shape (nq,).
        free: Indices of the velocity coordinates Newton moves.
        tol: Convergence on max |c| [m or rad].
        max_iter: Iteration limit.
        max_step: Largest step norm [rad or m].
        integrate: ``integrate(q, dv) -> q`` on the configuration manifold (default
            q[free] += dv[free], for nq == nv).
        stall: Stop after this many steps without a new smallest residual (a stalled start).

    Returns:
        NewtonResult of the smallest residual reached; when it did not converge, its
        residual_max is above `tol` (the caller names the closures at fault from `res`).
    """
    q = np.array(q0, dtype=float)
    best = None
    for it in range(max_iter + 1):
        res, jac = evaluate(q)
        err = float(np.abs(res).max()) if res.size else 0.0
        if best is None or err < best.residual_max:
            best = NewtonResult(q.copy(), err, it, res, jac)
        if err <= tol or it == max_iter or it - best.iterations > stall:
            break
        jp = jac[:, free]
        step = -min_norm(jp, res).x
        norm = math.sqrt(step @ step)
        if norm > max_step:
            step *= max_step / norm
        if integrate is None:
            q[free] += step
        else:
            dv = np.zeros(jac.shape[1])
            dv[free] = step
            q = integrate(q, dv)
    return best


def rates(jac, active, free, rate_active, bias=None):
    """Rates x with x[active] given and J x + bias = 0 (min-norm over `free`)."""
    x = np.zeros(jac.shape[1])
    x[active] = rate_active
    rhs = -np.dot(jac[:, active], np.asarray(rate_active, dtype=float))
    if bias is not None:
        rhs = rhs - bias
    sol = min_norm(jac[:, free], rhs)
    if sol.rank < len(free):
        raise ClosedLoopError("the passive motion is not determined")
    if not sol.consistent:
        raise ClosedLoopError("the constraint rows disagree")
    x[free] = sol.x
    return x


@dataclass
class ForceSolution:
    """Solution of [S J^T][tau; lambda] = b (`solve_forces`).

    Attributes:
        tau: Actuator forces, shape (n_act,).
        lam: Minimum-norm multipliers of the constraint rows, shape (m,).
        null_lam: Basis of the multipliers' indeterminate part, shape (m, k).
        cond: Condition number of [S J^T] over its retained singular values.
        rank: Its numerical rank.
    """

    tau: np.ndarray
    lam: np.ndarray
    null_lam: np.ndarray
    cond: float
    rank: int


def solve_forces(selection, jac, b):
    """Minimum-norm solve of S tau + J^T lambda = b, with its gates."""
    n_act = selection.shape[1]
    a = np.concatenate([selection, jac.T], axis=1)
    sol = min_norm(a, b)
    if not sol.consistent:
        raise ClosedLoopError("[S J^T] x = M qdd + h has no solution")
    null_tau = sol.null[:n_act]
    if null_tau.size and np.abs(null_tau).max() > 1e-6:
        raise ClosedLoopError("the actuator forces are not unique: dependent actuators")
    cond = float(sol.s[0] / sol.s[sol.rank - 1]) if sol.rank else math.inf
    return ForceSolution(sol.x[:n_act], sol.x[n_act:], sol.null[n_act:], cond, sol.rank)
