"""Engine-independent closed-loop core for any mechanism of section 9 (numpy only).

An engine supplies, per closure, the world pose and frame Jacobian of C_A and C_B (rows
[linear velocity of the frame origin; angular velocity], world axes) and their classical
accelerations at qdd = 0; this module turns them into loop-closure rows and solves the rest:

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
* locks q_j = q_j0 as rows e_j (their multiplier is the lock's generalized force);
* one rank-robust minimum-norm step (`min_norm`, SVD), used by the one Newton (`newton`),
  the rates (`rates`) and the force solve (`solve_forces`: [S J^T][tau; lambda] = M qdd + h,
  with a consistency gate, the uniqueness of tau and the indeterminate multipliers);
* idle directions (null space of the passive block with the actuators locked) and one
  singularity measure (the passive block's smallest singular value over its largest).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Rows per closure kind.
ROWS = {"3d": 3, "6d": 6, "revolute": 5, "universal": 4}
#: Relative singular-value threshold of every rank decision [-].
RANK_RTOL = 1e-9
#: Consistency gate: |A x - b| <= CONSISTENCY_RTOL * max(|b|, |A| |x|) (round-off of the solve).
CONSISTENCY_RTOL = 1e-9
#: Singularity: the passive block's s_min / s_max below this is a singular pose [-].
SINGULAR_RTOL = 1e-7


class ClosedLoopError(ValueError):
    """A closed-loop solve that has no unique, consistent answer (message for the user)."""


@dataclass(frozen=True)
class Frame:
    """One closure frame at one sample (world axes).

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


def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _jlog_inv(r):
    """Inverse right Jacobian of SO(3) at rotation vector r: d log(R)/dt = J^-1 omega_local."""
    th = math.sqrt(r @ r)
    k = _skew(r)
    if th < 1e-6:
        return np.eye(3) + 0.5 * k + k @ k / 12.0
    return np.eye(3) + 0.5 * k + (1.0 / th**2 - (1.0 + math.cos(th)) /
                                  (2.0 * th * math.sin(th))) * (k @ k)


def log3(rot):
    """Rotation vector r of a rotation matrix (|r| in [0, pi], exp([r]x) = rot)."""
    v = 0.5 * np.array([rot[2, 1] - rot[1, 2], rot[0, 2] - rot[2, 0], rot[1, 0] - rot[0, 1]])
    s = math.sqrt(v @ v)
    c = 0.5 * (rot[0, 0] + rot[1, 1] + rot[2, 2] - 1.0)
    angle = math.atan2(s, c)
    if c > -0.99:  # away from the half turn: r = angle v / sin(angle) (-> v at angle -> 0)
        return v * (angle / s if s > 1e-300 else 1.0)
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
        c.append(fa.rot @ r)
        rows.append(fa.rot @ _jlog_inv(r) @ fb.rot.T @ dj[3:])  # d/dt R_A log(.) at c = 0
    elif kind == "revolute":
        c.append(_z_to_w(fa.rot.T @ fb.rot[:, 2]))
        rows.append(fa.rot[:, :2].T @ dj[3:])
    elif kind == "universal":
        c.append([fa.rot[:, 0] @ fb.rot[:, 1]])
        rows.append(np.cross(fb.rot[:, 1], fa.rot[:, 0])[None] @ dj[3:])
    return np.concatenate(c), np.concatenate(rows)


def closure_drift(kind, fa, fb, qd):
    """Drift d of one closure's velocity rows: d/dt (J qd) = J qdd + d (needs `Frame.acc`)."""
    d = [fb.acc[:3] - fa.acc[:3]]
    dw = fb.acc[3:] - fa.acc[3:]  # alpha_B - alpha_A at qdd = 0
    om_a, om_b = fa.jac[3:] @ qd, fb.jac[3:] @ qd
    if kind == "6d":
        d.append(dw)
    elif kind == "revolute":  # d/dt (u . (om_B - om_A)) = u . dw + (om_A x u) . (om_B - om_A)
        u = fa.rot[:, :2].T
        d.append(u @ dw + np.cross(om_a, u) @ (om_b - om_a))
    elif kind == "universal":  # m = y_B x x_A
        x_a, y_b = fa.rot[:, 0], fb.rot[:, 1]
        m_dot = np.cross(np.cross(om_b, y_b), x_a) + np.cross(y_b, np.cross(om_a, x_a))
        d.append([np.cross(y_b, x_a) @ dw + m_dot @ (om_b - om_a)])
    return np.concatenate(d)


def wrench_map(kind, fa, fb):
    """W (6, rows): the wrench of A's body on B's body, world, about C_B's origin, = W lambda.

    The multiplier lambda of the velocity rows J = [rows of (V_B - V_A)] is the generalized
    force J^T lambda: a wrench W lambda on B at C_B and its opposite on A (coincident origins).
    """
    w = np.zeros((6, ROWS[kind]))
    w[:3, :3] = np.eye(3)
    if kind == "6d":
        w[3:, 3:] = np.eye(3)
    elif kind == "revolute":
        w[3:, 3:] = fa.rot[:, :2]
    elif kind == "universal":
        w[3:, 3] = np.cross(fb.rot[:, 1], fa.rot[:, 0])
    return w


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
        """True when A x = b holds to round-off (redundant rows that agree)."""
        return self.residual <= CONSISTENCY_RTOL * self.scale or self.scale == 0.0


def min_norm(a, b):
    """The one minimum-norm step: x = A^+ b by SVD, with rank, null space and residual."""
    u, s, vt = np.linalg.svd(a)
    rank = int(np.sum(s > RANK_RTOL * s[0])) if s.size and s[0] > 0 else 0
    x = vt[:rank].T @ ((u[:, :rank].T @ b) / s[:rank])
    residual = float(np.linalg.norm(a @ x - b))
    scale = max(float(np.linalg.norm(b)), (s[0] if s.size else 0.0) * float(np.linalg.norm(x)))
    return MinNorm(x, rank, s, vt[rank:].T, residual, scale)


@dataclass
class NewtonResult:
    """Outcome of `newton`: q, max |c|, iterations, and (c, J) at q."""

    q: np.ndarray
    residual_max: float
    iterations: int
    res: np.ndarray
    jac: np.ndarray


def newton(evaluate, q0, free, *, tol=1e-12, max_iter=60, max_step=0.5):
    """Solve c(q) = 0 over the coordinates `free` by minimum-norm Newton steps.

    Each step is dq_free = -J[:, free]^+ c (`min_norm`: redundant rows and rank deficiency
    are legal), clipped to `max_step` in norm far from the solution.

    Args:
        evaluate: ``evaluate(q) -> (c (m,), J (m, n))``.
        q0: Start, shape (n,).
        free: Indices of the coordinates Newton moves.
        tol: Convergence on max |c| [m or rad].
        max_iter: Iteration limit.
        max_step: Largest step norm [rad or m].

    Returns:
        NewtonResult; when it did not converge, its residual_max is above `tol` (the caller
        names the closures at fault from `res`).
    """
    q = np.array(q0, dtype=float)
    best = None
    for it in range(max_iter + 1):
        res, jac = evaluate(q)
        err = float(np.abs(res).max()) if res.size else 0.0
        if best is None or err < best.residual_max:
            best = NewtonResult(q.copy(), err, it, res, jac)
        if err <= tol or it == max_iter:
            break
        step = -min_norm(jac[:, free], res).x
        norm = math.sqrt(step @ step)
        if norm > max_step:
            step *= max_step / norm
        q[free] += step
    return best


def rates(jac, active, free, rate_active, bias=None):
    """Rates x with x[active] given and J x + bias = 0 (min-norm over `free`).

    Velocity: ``rates(J, a, p, qd_a)``; acceleration: ``rates(J, a, p, qdd_a, bias=drift)``.

    Raises:
        ClosedLoopError: the rows disagree (no consistent solution) or the free block has a
            null space (the motion is not determined by the actuators).
    """
    x = np.zeros(jac.shape[1])
    x[active] = rate_active
    rhs = -(jac[:, active] @ np.asarray(rate_active, dtype=float))
    if bias is not None:
        rhs = rhs - bias
    sol = min_norm(jac[:, free], rhs)
    if sol.rank < len(free):
        raise ClosedLoopError(f"the passive motion is not determined: the passive block of the "
                              f"constraint Jacobian has rank {sol.rank} < {len(free)}")
    if not sol.consistent:
        raise ClosedLoopError(f"the constraint rows disagree: residual {sol.residual:.3g} of "
                              f"scale {sol.scale:.3g}")
    x[free] = sol.x
    return x


def singularity_measure(jac_passive):
    """The passive block's smallest singular value over its largest (0: singular or idle)."""
    s = np.linalg.svd(jac_passive, compute_uv=False)
    if jac_passive.shape[0] < jac_passive.shape[1] or not s.size or s[0] == 0:
        return 0.0
    return float(s[-1] / s[0])


def idle_directions(jac_passive):
    """Null space of the passive block (motions with every actuator locked), (n_p, k)."""
    u, s, vt = np.linalg.svd(jac_passive)
    rank = int(np.sum(s > RANK_RTOL * s[0])) if s.size and s[0] > 0 else 0
    return vt[rank:].T


def moving_joints(direction, names, rtol=1e-6):
    """Names of the joints that move along a null-space direction (|component| > rtol max)."""
    mag = np.abs(direction)
    return [n for n, m in zip(names, mag, strict=True) if m > rtol * mag.max()]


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
    """Minimum-norm solve of S tau + J^T lambda = b (b = M qdd + h, generalized forces).

    Raises:
        ClosedLoopError: the system is inconsistent (residual above round-off relative to
            |b|: the actuators and constraints cannot balance the motion), or tau is not
            unique (dependent actuators).
    """
    n_act = selection.shape[1]
    a = np.concatenate([selection, jac.T], axis=1)
    sol = min_norm(a, b)
    if not sol.consistent:
        raise ClosedLoopError(f"[S J^T] x = M qdd + h has no solution: residual "
                              f"{sol.residual:.3g} relative to |b| = {np.linalg.norm(b):.3g} "
                              "(the actuators cannot hold the motion)")
    null_tau = sol.null[:n_act]
    if null_tau.size and np.abs(null_tau).max() > 1e-6:
        raise ClosedLoopError("the actuator forces are not unique: dependent actuators")
    cond = float(sol.s[0] / sol.s[sol.rank - 1]) if sol.rank else math.inf
    return ForceSolution(sol.x[:n_act], sol.x[n_act:], sol.null[n_act:], cond, sol.rank)
