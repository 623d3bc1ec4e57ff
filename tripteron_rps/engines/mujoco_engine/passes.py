"""The per-sample loops of the MuJoCo engine (`mujoco.Engine.kinematics` and `run`): hot path.

Three passes over the samples, each calling only the MuJoCo stages it reads, with everything
between the passes batched over samples (numpy on a leading sample axis):

1. `closure_pass`: warm-started Newton on the equality residuals (`efc_pos`, `efc_J` from
   `mj_kinematics`, `mj_comPos`, `mj_makeConstraint`: exactly what `mj_fwdPosition` leaves in
   them, without the mass matrix, its factor and the constraint projection). The iteration is
   `closed_loop.newton_passive`'s (same steps, clipping and tolerances), written out so that
   one sample costs two MuJoCo evaluations and one small LAPACK solve.
2. `rate_pass` (after the batched velocities): `mj_makeM` + `mj_fullM`, `mj_comVel` +
   `mj_rne` (qfrc_bias, as `mj_fwdVelocity` computes it: no tendons or passive forces here)
   and `mj_jacDot` at the equality sites (`Engine._drift`'s rows, batched here).
3. `wrench_pass` (after the batched least squares): `mj_rnePostConstraint` with
   efc_force = lambda and qacc = qdd on positions and velocities from `mj_kinematics`,
   `mj_comPos`, `mj_comVel`; it reads the equality rows' types and ids of the last
   `mj_makeConstraint`, which are the same at every configuration (all equalities always
   active), and the current site positions.

Each MjData array is fetched once per pass (the views stay valid; only the constraint arrays
are fetched again after each `mj_makeConstraint`), and 3-vector algebra stays out of the
loops: numpy costs about 1 us per call on small arrays, LAPACK through
`solvers.solve_small` about 3 (`np.linalg.solve`: 10).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from tripteron_rps import progress
from tripteron_rps.errors import WorkspaceError
from tripteron_rps.solvers import solve_small


def lagrange_weights(t):
    """Cubic extrapolation weights from the four previous samples, shape (N, 4).

    Row i (i >= 4) holds the Lagrange weights of samples i-4, i-3, i-2, i-1 at t_i (they sum
    to 1); rows 0-3 are zero (`Engine.predict` handles the first samples at lower order).
    """
    t = np.asarray(t, dtype=float)
    w = np.zeros((t.size, 4))
    if t.size <= 4:
        return w
    ti = t[4:]
    nodes = np.stack([t[j:t.size - 4 + j] for j in range(4)], axis=1)  # (N-4, 4)
    for j in range(4):
        wj = np.ones(ti.size)
        for k in range(4):
            if k != j:
                wj *= (ti - nodes[:, k]) / (nodes[:, j] - nodes[:, k])
        w[4:, j] = wj
    return w


class Newton:
    """`closed_loop.newton_passive` on the MuJoCo equalities of one engine (pass 1).

    The same iteration (`solvers.solve_small` on the passive columns, steps clipped to
    `max_step`, q moved by `mj_integratePos`), with the MjData views fetched once.

    Args:
        e: `mujoco.Engine`.
        tols: Tolerances tried in turn from the same start (`TOL_CLOSE`, then
            `TOL_CLOSE_FALLBACK`) [m; weld rotation rows 0.5 sin(angle / 2)].
    """

    def __init__(self, e, tols, max_iter=30, max_step=0.5):
        self.m, self.d = e.m, e.d
        self.qpos = e.d.qpos
        self.shape = (e.n_rows, e.m.nv)
        self.passive = e.passive
        self.dv = np.zeros(e.m.nv)
        self.tols, self.max_iter, self.max_step = tols, max_iter, max_step

    def solve(self, q, tol):
        """Newton from the start q (overwritten) to max |residual| <= tol.

        Returns:
            (q, max |residual|, iterations), or None (no convergence in `max_iter` steps); the
            engine's data then holds the evaluation at q.
        """
        m, d, qpos, dv, passive = self.m, self.d, self.qpos, self.dv, self.passive
        for it in range(self.max_iter + 1):
            qpos[:] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_makeConstraint(m, d)
            res = d.efc_pos
            vals = res.tolist()
            err = max(map(abs, vals))
            total = sum(vals)
            if total != total:  # a NaN that max() may have skipped
                err = math.nan
            if err <= tol:
                return q, err, it
            if it == self.max_iter:
                return None
            dvp = solve_small(d.efc_J.reshape(self.shape)[:, passive], -res)
            norm = math.sqrt(dvp.dot(dvp))
            if norm > self.max_step:
                dvp *= self.max_step / norm
            dv[passive] = dvp
            mujoco.mj_integratePos(m, q, dv, 1.0)
        return None

    def close(self, q):
        """`Engine.close` without the error: each tolerance in turn from q; None on failure."""
        out = self.solve(q.copy(), self.tols[0])
        if out is None:
            out = self.solve(q.copy(), self.tols[1])
        return out


def closure_pass(e, traj, a, start=None):
    """Closed configurations of every sample (module docstring, pass 1).

    Args:
        e: `mujoco.Engine`.
        traj: Trajectory (times; sample 0 by `Engine.start`).
        a: Actuated coordinates, shape (N, 3) [m].
        start: None, or the closed qpos before sample 0 (`Engine.start`'s `q0`).

    Returns:
        (q (N, nq), jac (N, n_rows, nv), residual (N,), iterations (N,)).

    Raises:
        WorkspaceError: a closure that Newton cannot reach (`Engine.diagnose` names the limb
            when it can); singular samples are refused before (`Engine.check_inputs`).
    """
    m, d = e.m, e.d
    n, ts = traj.t.size, traj.t
    qs, jac = np.zeros((n, m.nq)), np.zeros((n, e.n_rows, m.nv))
    jflat = jac.reshape(n, -1)
    residual, iterations = np.zeros(n), np.zeros(n)
    res0 = e.start(traj, a[0], start)
    qs[0], jac[0], residual[0], iterations[0] = res0.q, res0.jac, res0.residual_max, \
        res0.iterations
    weights = lagrange_weights(ts)
    linear = m.nq == m.nv  # hinges and slides only: extrapolate the coordinates directly
    tangent, act_q = np.zeros((3, m.nv)), e.act_q.tolist()
    inputs = a.tolist()
    close = e.newton.close
    for i in progress.iterate(range(1, n), "mujoco: closure"):
        if i < 4:
            q = e.predict(qs, ts, i)
        elif linear:
            q = weights[i] @ qs[i - 4:i]
        else:
            prev = qs[i - 1]
            for j in range(3):
                mujoco.mj_differentiatePos(m, tangent[j], 1.0, prev, qs[i - 4 + j])
            q = prev.copy()
            mujoco.mj_integratePos(m, q, weights[i, :3] @ tangent, 1.0)
        for k, value in zip(act_q, inputs[i], strict=True):
            q[k] = value
        out = close(q)
        if out is None:
            e.diagnose(traj, i)
            e.close(q, float(ts[i]))  # raises WorkspaceError with Newton's message
            raise WorkspaceError("MuJoCo loop closure failed", t=float(ts[i]))
        qs[i], residual[i], iterations[i] = out
        jflat[i] = d.efc_J
    if d.nefc != e.n_rows:
        raise RuntimeError(f"{d.nefc} equality rows, expected {e.n_rows}")
    return qs, jac, residual, iterations


def rate_pass(e, qs, qd):
    """M, qfrc_bias and the drift J_c' qd at every sample (module docstring, pass 2).

    Args:
        e: `mujoco.Engine`; qs: (N, nq); qd: closed-loop velocities (N, nv).

    Returns:
        (mass (N, nv, nv), bias (N, nv) [N, N m], drift (N, n_rows) [m/s^2; weld rows as
        `Engine._drift`]).
    """
    m, d = e.m, e.d
    n, nv = qs.shape[0], m.nv
    mass, bias = np.zeros((n, nv, nv)), np.zeros((n, nv))
    n_eq = len(e.eqs)
    acc = np.zeros((n, n_eq * 12))
    weld_rot = np.zeros((n, e._weld.size, 9))
    buf = e._jdot
    flat = buf.reshape(-1, nv)
    qpos, qvel, site_xpos, site_xmat = d.qpos, d.qvel, d.site_xpos, d.site_xmat
    calls = []  # mj_jacDot arguments per equality: (jacp1, jacr1, point1, body1, ... 2)
    for j, (etype, s1, s2, b1, b2, _ts, _k) in enumerate(e.eqs):
        weld = etype == int(mujoco.mjtEq.mjEQ_WELD)  # a connect has no rotational rows
        calls.append((buf[j, 0], buf[j, 1] if weld else None, site_xpos[s1], b1,
                      buf[j, 2], buf[j, 3] if weld else None, site_xpos[s2], b2))
    weld_frames = [(weld_rot[:, w], site_xmat[s]) for w, s in enumerate(e._weld_site2)]
    for i in progress.iterate(range(n), "mujoco: rates"):
        qpos[:] = qs[i]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_makeM(m, d)
        mujoco.mj_fullM(m, d, mass[i])
        qvel[:] = qd[i]
        mujoco.mj_comVel(m, d)
        mujoco.mj_rne(m, d, 0, bias[i])
        for jp1, jr1, p1, b1, jp2, jr2, p2, b2 in calls:
            mujoco.mj_jacDot(m, d, jp1, jr1, p1, b1)
            mujoco.mj_jacDot(m, d, jp2, jr2, p2, b2)
        acc[i] = flat @ qd[i]
        for rot, frame in weld_frames:
            rot[i] = frame
    return mass, bias, e.drift_rows(acc, weld_rot.reshape(n, -1, 3, 3))


def wrench_pass(e, qs, qd, qdd, lam, null):
    """`mj_rnePostConstraint` at every sample (module docstring, pass 3).

    Args:
        e: `mujoco.Engine`; qs (N, nq), qd, qdd (N, nv); lam: multipliers (N, n_rows);
        null: self-stress directions of lambda (N, n_rows, k) (k = 0: modified variant).

    Returns:
        (cfrc (k + 1, N, n_tree, 6): `cfrc_int` [moment; force] of `Engine.tree_body` with
        efc_force = lam, then lam + null[..., j]; their reference points
        subtree_com[body_rootid] (N, n_tree, 3); site_xpos (N, nsite, 3); the pose body's
        xpos (N, 3) and xquat (N, 4) (w, x, y, z)).
    """
    m, d = e.m, e.d
    n, k = qs.shape[0], null.shape[2]
    cfrc = np.zeros((k + 1, n, m.nbody, 6))
    sites, com = np.zeros((n, m.nsite, 3)), np.zeros((n, m.nbody, 3))
    pose = np.zeros((n, 7))
    qpos, qvel, qacc, force = d.qpos, d.qvel, d.qacc, d.efc_force
    if force.size != e.n_rows:
        raise RuntimeError(f"{force.size} constraint rows, expected {e.n_rows}")
    cfrc_int, site_xpos, subtree_com = d.cfrc_int, d.site_xpos, d.subtree_com
    rigid = e.params.mechanism == "rps"  # the platform pose is a body's, not a site's
    body_pos, body_quat = d.xpos[e.pose_body], d.xquat[e.pose_body]
    shifted = lam[None] + null.transpose(2, 0, 1)  # (k, N, n_rows): lambda + each direction
    for i in progress.iterate(range(n), "mujoco: wrenches"):
        qpos[:] = qs[i]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        qvel[:] = qd[i]
        mujoco.mj_comVel(m, d)
        qacc[:] = qdd[i]
        force[:] = lam[i]
        mujoco.mj_rnePostConstraint(m, d)
        cfrc[0, i] = cfrc_int
        sites[i], com[i] = site_xpos, subtree_com
        if rigid:
            pose[i, :3], pose[i, 3:] = body_pos, body_quat
        for j in range(k):
            force[:] = shifted[j, i]
            mujoco.mj_rnePostConstraint(m, d)
            cfrc[j + 1, i] = cfrc_int
    return (cfrc[:, :, e.tree_body], com[:, e.tree_root], sites, pose[:, :3], pose[:, 3:])
