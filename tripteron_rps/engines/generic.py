"""The engine-independent half of every generic engine: rows, Newton, the batched solve.

An engine subclasses `MechanismModel` and supplies four hooks, in its own coordinate order
(one coordinate per moving joint; k closures, their 2k frames ordered C_A of every closure,
then C_B of every closure):

* ``frames(q)`` at one configuration -> frame origins (2k, 3) [m], axes (2k, 3, 3) (columns,
  world) and Jacobians (2k, 6, n) (rows [v; omega] of the origin, world axes); views of
  reused buffers are fine (the caller copies them);
* ``dynamics_pass(q, qd)`` over N samples -> (acc, ctx): the frames' classical
  accelerations at qdd = 0 (N, 2k, 6) and whatever the next two hooks need (``ctx``);
* ``tree_forces(ctx, qdd)`` -> b = M qdd + h (N, n) (generalized forces, gravity included);
* ``wrench_pass(ctx, qdd, loops, pos)`` -> (N, n_joints, 6) parent-on-child wrenches of
  ``mech.joints`` (world axes, about each joint origin) with closure c's loop wrench
  ``loops[:, c]`` (A on B about C_B's origin ``pos[:, k + c]``) applied on B's body and its
  opposite on A's.

The hooks only call the engine to fill sample-major arrays; everything else (the closure
and lock rows, Newton, the continuation along a trajectory, rates, the force solve, loop
wrenches, indeterminate columns) is the batched core's (`tripteron_rps.closed_loop`),
here, once. A single configuration is a batch of 1.
"""

from __future__ import annotations

import numpy as np

from .. import closed_loop as cl
from ..errors import WorkspaceError
from ..mechanism import structure
from ..mechanism.description import output_columns

#: Newton tolerance on every closure and lock row [m or rad], and the target the trajectory
#: solve aims at first (a few ulp of metre-sized coordinates: from the extrapolated start
#: one step gets near 1e-12, a second one to round-off, which keeps the forces of
#: centimetre-sized models at relative round-off too).
NEWTON_TOL, NEWTON_TARGET = 1e-12, 1e-14
#: Samples solved together by the batched Newton (extrapolated up to BLOCK steps ahead).
BLOCK = 16


class MechanismModel:
    """Closure and lock rows of a `Mechanism` in an engine's coordinates (a base class).

    Attributes:
        mech: The description.
        idx: Joint name -> coordinate index; coord_names the inverse (list).
        act, free, locked, prismatic: Coordinate indices of the actuated joints (name_mot
            order), of the others (passive and locked), of the locked joints, of the sliders.
        selection: S, (n, n_act).
        q_init: initial_configuration (others 0), (n,); q_lock the locked values.
        rows: Rows per closure (yaml order); kinds their kinds; k their number.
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
        self.kinds = [c.kind for c in mech.closures]
        self.k = len(self.kinds)
        self.rows = [cl.ROWS[kind] for kind in self.kinds]
        self.n_loop = sum(self.rows)
        self.order = np.array([idx[j.name] for j in mech.joints], dtype=int)

    # -- rows ----------------------------------------------------------------------------
    def frames_batch(self, q, out=None, which=None):
        """`frames` of N configurations: pos (N, 2k, 3), rot (N, 2k, 3, 3), jac (N, 2k, 6, n).

        `out`: arrays (pos, rot, jac) to fill at the rows `which` (default: new arrays).
        """
        n = q.shape[0]
        if out is None:
            out = (np.empty((n, 2 * self.k, 3)), np.empty((n, 2 * self.k, 3, 3)),
                   np.empty((n, 2 * self.k, 6, q.shape[1])))
            which = range(n)
        pos, rot, jac = out
        for x, i in zip(q, which, strict=True):
            pos[i], rot[i], jac[i] = self.frames(x)
        return out

    def rows_batch(self, q, pos, rot, jac, velocity_rows=False):
        """The rows c (N, m) and J (N, m, n) of N samples' frames (closures, then the locks)."""
        k = self.k
        c, j = cl.closure_rows(self.kinds, pos[:, :k], rot[:, :k], jac[:, :k], pos[:, k:],
                               rot[:, k:], jac[:, k:], velocity_rows=velocity_rows)
        n = q.shape[0]
        c = np.concatenate([c, q[:, self.locked] - self.q_lock], axis=1)
        j = np.concatenate([j, np.broadcast_to(self._lock_rows, (n,) + self._lock_rows.shape)],
                           axis=1)
        return c, j

    def constraints(self, q):
        """c(q) (m,) and J (m, n) at one configuration (rows: closures, then the locks)."""
        c, j = self.rows_batch(q[None], *self.frames_batch(q[None]))
        return c[0], j[0]

    def evaluate(self, q, which=None):
        """`rows_batch` at N configurations (a `closed_loop.newton` evaluation)."""
        return self.rows_batch(q, *self.frames_batch(q))

    def closure_residuals(self, res):
        """Max |c| per closure (yaml order) from the stacked residual."""
        out, k = [], 0
        for n in self.rows:
            out.append(float(np.abs(res[k:k + n]).max()))
            k += n
        return out

    def close(self, q0, t=None):
        """Newton from q0 (actuated coordinates as given); WorkspaceError naming closures.

        Returns:
            `closed_loop.NewtonResult` of the one problem (arrays of length 1).
        """
        result = cl.newton(self.evaluate, q0[None], self.free, tol=NEWTON_TOL)
        if not result.residual_max[0] <= NEWTON_TOL:  # (also a non-finite residual)
            bad = [f"closure {c.index} ({c.frame_a} -> {c.frame_b}, {c.kind}) residual "
                   f"{r:.3g}" for c, r in zip(self.mech.closures,
                                              self.closure_residuals(result.res[0]),
                                              strict=True)
                   if r > NEWTON_TOL]
            raise WorkspaceError("the loops cannot be closed: " + "; ".join(
                bad or [f"locks residual {result.residual_max[0]:.3g}"]), t=t)
        return result

    def loop_part_wrenches(self, q, loops, pos):
        """Joint wrenches (N, n_joints, 6) of the loop wrenches alone (no motion, no gravity).

        The wrench pass at rest with and without them, subtracted (gravity cancels).
        """
        zero = np.zeros_like(q)
        _, ctx = self.dynamics_pass(q, zero)
        return (self.wrench_pass(ctx, zero, loops, pos)
                - self.wrench_pass(ctx, zero, np.zeros_like(loops), pos))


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


def closure_pass(model, traj, fast=True, start=None):
    """The closed configuration of every sample (N, n), its frames, and the fast-path flag.

    Sample 0 by `MechanismModel.close` from the initial configuration (the section-9
    assembly; then the idle directions and dependent actuators are refused); then blocks of
    `BLOCK` samples, each started from the extrapolation of the last four solutions
    (`closed_loop.extrapolate`) and solved together to `NEWTON_TARGET`. A sample a
    block leaves above `NEWTON_TOL` is redone alone from the previous sample's solution
    (`close` names the closures if that fails too, after any earlier singular sample).
    `fast`: where the passive block is square and regular (no redundant rows), Newton steps
    by LU (else the minimum-norm SVD step). `start`: None, or a closed configuration near
    sample 0 (the last one of the previous chunk, `tripteron_rps.chunks`) that sample 0 is
    closed from instead of the initial configuration: the assembly branch is the one the
    trajectory is on.

    Returns:
        (q, pos, rot, jac, lu): the frames as `frames_batch`'s at q; lu: the fast path holds.
    """
    n, t = len(traj.t), traj.t
    guess = (model.q_init if start is None else np.asarray(start, dtype=float)).copy()
    guess[model.act] = traj.q[0]
    q0 = model.close(guess, t=float(t[0])).q[0]
    st = structure.structure(model, q0)
    structure.require_determined(model.mech, st)
    lu = bool(fast and st.rows == len(model.free) == st.passive_rank)
    q = np.empty((n, q0.size))
    frames = (np.empty((n, 2 * model.k, 3)), np.empty((n, 2 * model.k, 3, 3)),
              np.empty((n, 2 * model.k, 6, q0.size)))
    at = np.full((n, q0.size), np.nan)  # the configuration each sample's frames are of

    def evaluate(x, which, offset=0):  # fills the frames of the samples offset + which
        rows = which + offset
        model.frames_batch(x, frames, rows)
        at[rows] = x
        return model.rows_batch(x, *(f[rows] for f in frames), velocity_rows=True)

    q[:1] = cl.newton(evaluate, q0[None], model.free, tol=NEWTON_TARGET, max_iter=3,
                      lu=lu).q
    for start in range(1, n, BLOCK):
        block = slice(start, min(start + BLOCK, n))
        guess = cl.extrapolate(t[:start], q[:start], t[block])
        guess[:, model.act] = traj.q[block]
        res = cl.newton(lambda x, w, s=start: evaluate(x, w, s), guess, model.free,
                        tol=NEWTON_TARGET, max_iter=8, lu=lu)
        q[block] = res.q
        for i in np.flatnonzero(~(res.residual_max <= NEWTON_TOL)) + start:
            retry = q[i - 1].copy()
            retry[model.act] = traj.q[i]
            try:
                q[i] = model.close(retry, t=float(t[i])).q[0]
            except WorkspaceError:
                done = np.arange(i)  # an earlier singular sample is the cause
                jac = model.rows_batch(q[done], *(f[done] for f in frames))[1]
                _require_regular_along(jac[:, :, model.free], t)
                raise
    stale = np.flatnonzero(~np.all(at == q, axis=1))  # best iterate not the last evaluated
    if stale.size:
        model.frames_batch(q[stale], frames, stale)
    return (q, *frames, lu)


def solve_states(model, traj, fast=True, start=None):
    """Output table and tree states along a trajectory: (table, q, qd, qdd (N, n)).

    `closure_pass`, then over all samples at once: the singularity measure (the first
    singular sample is refused), the rates (J qd = 0, J qdd + drift = 0 with the actuated
    rates given), b = M qdd + h, the force solve [S J^T][tau; lambda] = b (minimum norm,
    consistency gate, unique tau; by LU on the fast path), the loop wrenches and the joint
    wrenches. Columns: `output_columns`. `start`: as for `closure_pass`.
    """
    k = model.k
    q, pos, rot, jac, lu = closure_pass(model, traj, fast, start)
    _, j_c = model.rows_batch(q, pos, rot, jac)
    _require_regular_along(j_c[:, :, model.free], traj.t)
    try:
        qd = cl.rates(j_c, model.act, model.free, traj.qd, full_rank=True, lu=lu)
        acc, ctx = model.dynamics_pass(q, qd)
        drift = cl.closure_drift(model.kinds, rot[:, :k], jac[:, :k], acc[:, :k],
                                 rot[:, k:], jac[:, k:], acc[:, k:], qd)
        drift = np.concatenate([drift, np.zeros((len(traj.t), model.locked.size))], axis=1)
        qdd = cl.rates(j_c, model.act, model.free, traj.qdd, bias=drift, full_rank=True,
                       lu=lu)
        b = model.tree_forces(ctx, qdd)
        tau, lam = cl.solve_forces(model.selection, j_c, b,
                                   free=model.free if lu else None)[:2]
    except cl.ClosedLoopError as exc:
        raise WorkspaceError(exc.args[0], t=float(traj.t[exc.args[1]])) from None
    loops = cl.loop_wrenches(model.kinds, rot[:, :k], rot[:, k:], lam[:, :model.n_loop])
    wrenches = model.wrench_pass(ctx, qdd, loops, pos)
    n = len(traj.t)
    table = np.concatenate([traj.t[:, None], traj.q, tau, wrenches.reshape(n, -1),
                            loops.reshape(n, -1), lam[:, model.n_loop:]], axis=1)
    return table, q, qd, qdd


def indeterminate_columns(model):
    """Output columns that move along the null space of [S J^T] at the assembled pose."""
    mech, k = model.mech, model.k
    q = model.close(model.q_init).q
    pos, rot, jac = model.frames_batch(q)
    _, j = model.rows_batch(q, pos, rot, jac)
    null = cl.solve_forces(model.selection, j, np.zeros(q.shape))[2][0]
    cols = output_columns(mech)
    prefix = 1 + 2 * len(mech.actuated)
    bad = set()
    for v in null.T:
        lam = v[None, :model.n_loop]
        loops = cl.loop_wrenches(model.kinds, rot[:, :k], rot[:, k:], lam)
        wrenches = model.loop_part_wrenches(q, loops, pos)
        moved = np.concatenate([wrenches[0].ravel(), loops[0].ravel(), v[model.n_loop:]])
        bad |= {cols[prefix + i] for i in np.flatnonzero(np.abs(moved) > 1e-8)}
    return bad
