"""The engine-independent half of every generic engine: rows, continuation, per-sample solve.

An engine subclasses `MechanismModel` and supplies three things, all in its own coordinate
order (one coordinate per moving joint):

* ``frame_pairs(q, qd=None)`` -> per closure (`closed_loop.Frame` A, Frame B), with the
  classical accelerations at qdd = 0 when qd is given;
* ``inverse_dynamics(q, qd, qdd)`` -> b = M qdd + h (generalized forces, gravity included);
* ``joint_wrenches(q, qd, qdd, lam, pairs, with_motion=True)`` -> (n, 6) parent-on-child
  wrenches (world axes, about each joint origin) with closure k's wrench W lambda_k applied on
  B's body at C_B's origin and its opposite on A's body (``with_motion=False``: the
  multipliers' part alone, no motion and no gravity).

Everything else (the closure and lock rows, Newton, the continuation along a trajectory,
rates, the force solve, loop wrenches, indeterminate columns) is here, once.
"""

from __future__ import annotations

import numpy as np

from .. import closed_loop as cl
from ..errors import WorkspaceError
from ..mechanism import structure
from ..mechanism.description import output_columns

#: Newton tolerance on every closure and lock row [m or rad].
NEWTON_TOL = 1e-12


class MechanismModel:
    """Closure and lock rows of a `Mechanism` in an engine's coordinates (a base class).

    Attributes:
        mech: The description.
        idx: Joint name -> coordinate index; coord_names the inverse (list).
        act, free, locked, prismatic: Coordinate indices of the actuated joints (name_mot
            order), of the others (passive and locked), of the locked joints, of the sliders.
        selection: S, (n, n_act).
        q_init: initial_configuration (others 0), (n,); q_lock the locked values.
        rows: Rows per closure (yaml order).
    """

    def __init__(self, mech, idx):
        self.mech = mech
        self.idx = dict(idx)
        n = len(self.idx)
        self.coord_names = sorted(self.idx, key=self.idx.get)
        self.prismatic = np.array([idx[j.name] for j in mech.joints if j.type == "prismatic"],
                                  dtype=int)
        self.act = np.array([idx[j] for j in mech.actuated], dtype=int)
        self.locked = np.array([idx[j] for j in mech.locked], dtype=int)
        self.free = np.array([i for i in range(n) if i not in set(self.act)], dtype=int)
        self.selection = np.zeros((n, len(self.act)))
        self.selection[self.act, np.arange(len(self.act))] = 1.0
        self.q_init = np.zeros(n)
        for j, v in mech.initial_configuration.items():
            self.q_init[idx[j]] = v
        self.q_lock = self.q_init[self.locked].copy()
        self._lock_rows = np.zeros((len(self.locked), n))  # J rows e_j of the locks
        self._lock_rows[np.arange(len(self.locked)), self.locked] = 1.0
        self.rows = [cl.ROWS[c.kind] for c in mech.closures]
        #: Newton's step solver: None (the minimum-norm SVD step) or `closed_loop.solve_small`
        #: (LU), which `solve_states` selects when the passive block is square and regular.
        self.newton_solve = None

    def constraints(self, q, pairs=None):
        """c(q) and J (rows: closures in yaml order, then the locks)."""
        pairs = self.frame_pairs(q) if pairs is None else pairs
        cs, js = [], []
        for c, (fa, fb) in zip(self.mech.closures, pairs, strict=True):
            r, j = cl.closure_rows(c.kind, fa, fb)
            cs.append(r)
            js.append(j)
        cs.append(q[self.locked] - self.q_lock)
        js.append(self._lock_rows)
        return np.concatenate(cs), np.concatenate(js)

    def drift(self, q, qd, pairs=None):
        """Drift of every row (locks: 0) at (q, qd)."""
        pairs = self.frame_pairs(q, qd) if pairs is None else pairs
        parts = [cl.closure_drift(c.kind, fa, fb, qd)
                 for c, (fa, fb) in zip(self.mech.closures, pairs, strict=True)]
        return np.concatenate(parts + [np.zeros(len(self.locked))])

    def closure_residuals(self, res):
        """Max |c| per closure (yaml order) from the stacked residual."""
        out, k = [], 0
        for n in self.rows:
            out.append(float(np.abs(res[k:k + n]).max()))
            k += n
        return out

    def close(self, q0, t=None):
        """Newton from q0 (actuated coordinates as given); WorkspaceError naming closures."""
        result = cl.newton(self.constraints, q0, self.free, tol=NEWTON_TOL,
                           solve=self.newton_solve)
        if not result.residual_max <= NEWTON_TOL:  # (also a non-finite residual)
            bad = [f"closure {c.index} ({c.frame_a} -> {c.frame_b}, {c.kind}) residual "
                   f"{r:.3g}" for c, r in zip(self.mech.closures,
                                              self.closure_residuals(result.res), strict=True)
                   if r > NEWTON_TOL]
            raise WorkspaceError("the loops cannot be closed: " + "; ".join(
                bad or [f"locks residual {result.residual_max:.3g}"]), t=t)
        return result

    def wrench_maps(self, pairs):
        """Per closure W (6, rows): its loop wrench (A on B, world, at C_B) = W lambda_k."""
        return [cl.wrench_map(c.kind, fa, fb)
                for c, (fa, fb) in zip(self.mech.closures, pairs, strict=True)]

    def loop_wrenches(self, lam, pairs):
        """Loop wrenches (k, 6) from the closure multipliers."""
        out, k = [], 0
        for w in self.wrench_maps(pairs):
            out.append(w @ lam[k:k + w.shape[1]])
            k += w.shape[1]
        return np.array(out).reshape(-1, 6)

    def sample(self, q, qd_act, qdd_act, t=None, jac=None, lu=False):
        """Rates, forces and wrenches at one closed configuration q.

        `jac`: the constraint Jacobian at q if known (Newton's last evaluation). `lu`: the
        passive block is square and regular (the fast path: one `closed_loop.PassiveLU`
        serves the rates and the force solve; the singularity measure is left to the
        caller, who tests a whole trajectory's blocks at once: measure None).

        Returns:
            (qd, qdd, ForceSolution, joint wrenches (n, 6) engine order, loop wrenches
            (k, 6), measure) where measure is `closed_loop.singularity_measure`.
        """
        if jac is None:
            _, jac = self.constraints(q)
        measure = svd = None
        jp = jac[:, self.free]
        if not lu:  # one SVD: the measure and both rates
            svd = np.linalg.svd(jp) if jp.size else None
            measure = cl.singularity_measure(jp, s=None if svd is None else svd[1])
            _require_regular(measure, t)
        try:
            factor = cl.PassiveLU(jp) if lu else None
            qd = cl.rates(jac, self.act, self.free, qd_act, lu=factor, svd=svd)
            pairs = self.frame_pairs(q, qd)
            qdd = cl.rates(jac, self.act, self.free, qdd_act, bias=self.drift(q, qd, pairs),
                           lu=factor, svd=svd)
            sol = cl.solve_forces(self.selection, jac, self.inverse_dynamics(q, qd, qdd),
                                  lu=factor)
        except cl.ClosedLoopError as exc:
            raise WorkspaceError(str(exc), t=t) from None
        n_loop = sum(self.rows)
        wrenches = self.joint_wrenches(q, qd, qdd, sol.lam[:n_loop], pairs)
        return qd, qdd, sol, wrenches, self.loop_wrenches(sol.lam[:n_loop], pairs), measure


def _require_regular(measure, t):
    if measure < cl.SINGULAR_RTOL:
        raise WorkspaceError(f"singular pose: the passive block's s_min/s_max = "
                             f"{measure:.3g} < {cl.SINGULAR_RTOL:g}", t=t)


def _require_regular_along(blocks, t):
    """`_require_regular` on a run of passive blocks (N, m, p): the first singular one."""
    if len(blocks):
        finite = np.isfinite(blocks).all(axis=(1, 2))
        measures = np.zeros(len(blocks))
        measures[finite] = cl.singularity_measure(blocks[finite])
        bad = np.flatnonzero(~(measures >= cl.SINGULAR_RTOL))
        if bad.size:
            _require_regular(measures[bad[0]], t[bad[0]])


def solve_states(model, traj, fast=True):
    """Output table and tree states along a trajectory: (table, q, qd, qdd (N, n)).

    The first sample is assembled by Newton from `initial_configuration` with the actuated
    joints at the sample (then the idle directions and dependent actuators are refused);
    each later one starts from the previous sample's second-order prediction. `fast`: where
    the passive block is square and regular (no redundant rows), Newton steps, rates and the
    force solve by LU, and the singularity measure of all samples in one batched SVD (a
    failure at a sample first reports an earlier singular one, as sample order would).
    """
    mech = model.mech
    order = [model.idx[j.name] for j in mech.joints]
    n_loop = sum(model.rows)
    out = np.empty((len(traj.t), len(output_columns(mech))))
    states = np.empty((3, len(traj.t), len(order)))
    blocks = None
    q = qd = qdd = None
    for i, t in enumerate(traj.t):
        if q is None:
            guess = model.q_init.copy()
        else:
            dt = t - traj.t[i - 1]
            guess = q + qd * dt + 0.5 * qdd * dt * dt
        guess[model.act] = traj.q[i]
        closed_here = 0
        try:
            closed = model.close(guess, t=t)
            q = closed.q
            if i == 0:
                st = structure.structure(model, q)
                structure.require_determined(mech, st)
                square = st.rows == len(model.free) == st.passive_rank
                model.newton_solve = cl.solve_small if fast and square else None
                if fast and square:
                    blocks = np.empty((len(traj.t), st.rows, len(model.free)))
            if blocks is not None:
                blocks[i] = closed.jac[:, model.free]
                closed_here = 1
            qd, qdd, sol, wrenches, loops, _ = model.sample(
                q, traj.qd[i], traj.qdd[i], t=t, jac=closed.jac, lu=blocks is not None)
        except WorkspaceError:
            if blocks is not None:  # an earlier (or this) singular sample is the cause
                _require_regular_along(blocks[:i + closed_here], traj.t)
            raise
        out[i] = np.concatenate([[t], traj.q[i], sol.tau, wrenches[order].ravel(),
                                 loops.ravel(), sol.lam[n_loop:]])
        states[:, i] = q, qd, qdd
    if blocks is not None:
        _require_regular_along(blocks, traj.t)
    return out, *states


def indeterminate_columns(model):
    """Output columns that move along the null space of [S J^T] at the assembled pose."""
    mech = model.mech
    q = model.close(model.q_init).q
    pairs = model.frame_pairs(q)
    _, jac = model.constraints(q, pairs)
    sol = cl.solve_forces(model.selection, jac, np.zeros(len(q)))
    cols = output_columns(mech)
    n_loop = sum(model.rows)
    order = [model.idx[j.name] for j in mech.joints]
    prefix = 1 + 2 * len(mech.actuated)
    bad = set()
    for v in sol.null_lam.T:
        wrenches = model.joint_wrenches(q, None, None, v[:n_loop], pairs, with_motion=False)
        moved = np.concatenate([wrenches[order].ravel(),
                                model.loop_wrenches(v[:n_loop], pairs).ravel(), v[n_loop:]])
        bad |= {cols[prefix + i] for i in np.flatnonzero(np.abs(moved) > 1e-8)}
    return bad
