"""Pinocchio engine, step 1 sample after sample: the sequential continuation.

Sample 0 from the yaml's elbow branch (Tripteron, `modelgen.tripteron_assembly`) or the level
home pose continued in small leg-length steps (3-RPS); each later sample warm-started from a
cubic Lagrange extrapolation of the previous solutions (`_predict`, error O(dt^4)), one step
with the equally extrapolated J_c from the residual at the prediction, then c and the exact
J_c (`Engine.evaluate`), and Newton (`closed_loop.newton_passive`) only if c is still above
`NEWTON_TOL`. `kinematics.positions` runs it on every sample, or on the coarse samples of its
coarse-to-fine pass.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from tripteron_rps import progress
from tripteron_rps.engines import closed_loop as cl
from tripteron_rps.engines import modelgen
from tripteron_rps.errors import WorkspaceError
from tripteron_rps.solvers import solve_small

NEWTON_TOL = 1e-14  # [m, -] closure residual at convergence (the engines' bound: <= 1e-12)



ASSEMBLY_STEP = 0.01  # [m] leg-length step of the 3-RPS continuation from home



PREDICT_POINTS = 4  # past solutions in the warm-start extrapolation (cubic)



QUASI_MAX_STEP = 0.5  # [m, rad] largest extrapolated-Jacobian step (newton_passive's max_step)



def _newton(eng, q, t):
    """Close the loops from q by Newton, or raise a WorkspaceError at time t."""
    try:
        return cl.newton_passive(eng.evaluate, q, eng.sys.passive, integrate=eng.integrate,
                                 tol=NEWTON_TOL)
    except cl.ClosureError as exc:
        raise WorkspaceError(f"the loops cannot be closed ({exc})", t=float(t)) from None



def _start(eng, params, traj, variant, s0, start=None):
    """Assembled configuration at sample 0 (yaml branch / home pose continued to s0).

    `start`: a closed configuration near sample 0 (the last one of the previous chunk of a
    trajectory, `tripteron_rps.chunks`), from which Newton continues instead: the branch is
    the one the trajectory is on.
    """
    sys = eng.sys
    if start is not None:
        q = np.array(start, dtype=float)
        q[eng.act_q] = s0
        return _newton(eng, q, traj.t[0]).q
    if params.mechanism == "tripteron":
        return sys.q_of(modelgen.tripteron_assembly(params, traj.q[0], variant, t=traj.t[0]))
    coords, pos, quat = modelgen.rps_home(params)
    q = sys.q_of(coords, (pos, quat))
    s_home = q[eng.act_q].copy()
    n = max(1, int(np.ceil(np.max(np.abs(s0 - s_home)) / ASSEMBLY_STEP)))
    for i in range(1, n + 1):
        q[eng.act_q] = s_home + (s0 - s_home) * i / n
        q = _newton(eng, q, traj.t[0]).q
    return q



def lagrange(nodes, x):
    """Lagrange basis weights at x of the nodes (last axis), shape of `nodes`."""
    m = nodes.shape[-1]
    w = np.ones_like(nodes)
    for j in range(m):
        for k in range(m):
            if k != j:
                w[..., j] *= (x - nodes[..., k]) / (nodes[..., j] - nodes[..., k])
    return w



def extrapolation_weights(t):
    """Per sample i: (indices, weights) of the past solutions in `_predict`, precomputed.

    Returns:
        (idx (N, P), w (N, P)): q_i is extrapolated from q[idx[i]] with weights w[i]
        (Lagrange through the last min(i, P) solutions; unused slots weigh 0).
    """
    n, p = t.size, PREDICT_POINTS
    idx = np.zeros((n, p), dtype=int)
    w = np.zeros((n, p))
    for i in range(1, min(n, p)):  # the first samples: fewer points
        idx[i, :i] = np.arange(i)
        w[i, :i] = lagrange(t[:i], t[i])
    if n > p:
        rows = np.arange(p, n)[:, None] - p + np.arange(p)  # i-P .. i-1
        idx[p:] = rows
        w[p:] = lagrange(t[rows], t[p:])
    return idx, w



def _predict(model, qs, i, idx, w):
    """Warm start for sample i >= 1 from the solutions before it.

    Lagrange extrapolation through the last (up to) four solutions: error O(dt^4), so one
    Newton step then suffices. The configuration is extrapolated component by component (the
    3-RPS platform's unit quaternion too, then normalised, `pin.normalize`: a smooth curve in
    R^4 projected back, so the error stays O(dt^4); the stored quaternions are continuous,
    each Newton solution being `pin.integrate` of the previous prediction).
    """
    q = np.dot(w[i], qs[i - PREDICT_POINTS:i] if i >= PREDICT_POINTS else qs[idx[i]])
    return q if model.nq == model.nv else pin.normalize(model, q)



def _allocate(eng, n):
    """The per-sample arrays filled by the passes (see `positions`)."""
    return {"q": np.zeros((n, eng.model.nq)), "jac": np.zeros((n, eng.closure_set.n_rows, eng.nv)),
            "trans": np.zeros((n, len(eng.joints), 3)),
            "rot": np.zeros((n, len(eng.joints), 3, 3)), "closure_residual": np.zeros(n),
            "newton_iterations": np.zeros(n)}



def _sequential(eng, params, traj, variant, s, rows, out, max_jump=np.inf, first=0,
                start=None):
    """The sequential pass over the samples `rows` (increasing, rows[0] = 0), into `out`.

    Per sample from the fifth on: the residual at the prediction (forward kinematics only),
    one step with the Lagrange-extrapolated J_c of the previous samples (error O(dt^4)
    relative to J_c at the prediction, so the step is Newton's to that order: from a
    prediction O(dt^4) off, the result is converged to round-off), then c and the exact J_c
    there; `closed_loop.newton_passive` continues only if c is above `NEWTON_TOL`. The first
    samples take Newton from the prediction directly. A solution farther than `max_jump` from
    its prediction (largest coordinate) raises `_Redo`. The first `first` rows are already
    solved in `out` (their q and J_c start the extrapolation). `start`: as for `_start`.
    """
    n, nv, big = len(rows), eng.nv, PREDICT_POINTS
    n_rows = eng.closure_set.n_rows
    qs, jacs = np.zeros((n, eng.model.nq)), np.zeros((n, n_rows, nv))
    trans, rot = out["trans"], out["rot"]
    resid, iters = out["closure_residual"], out["newton_iterations"]
    model, trans_views, rot_views = eng.model, eng.trans_views, eng.rot_views
    evaluate, residual, passive, integrate, act_q = (
        eng.evaluate, eng.residual, eng.sys.passive, eng.integrate, eng.act_q)
    jac_rows = jacs.reshape(n, -1)
    max_step2 = QUASI_MAX_STEP**2
    t = traj.t[rows]
    idx, w = extrapolation_weights(t)
    qs[:first], jacs[:first] = out["q"][rows[:first]], out["jac"][rows[:first]]
    for j in progress.iterate(range(first, n), "pinocchio: closure"):
        i = rows[j]
        q = _start(eng, params, traj, variant, s[0], start) if j == 0 else _predict(
            model, qs, j, idx, w)
        q[act_q] = s[i]
        q_pred = q.copy() if j >= big and max_jump < np.inf else None
        err, steps = np.inf, 0
        if j >= big:  # one step with the extrapolated Jacobian, then c and J_c there
            jp = np.dot(w[j], jac_rows[j - big:j]).reshape(n_rows, nv)[:, passive]
            dvp = solve_small(jp, -residual(q))
            if np.dot(dvp, dvp) <= max_step2:  # else leave it to newton_passive's clipped steps
                if integrate is None:
                    q[passive] += dvp
                else:
                    dv = np.zeros(nv)
                    dv[passive] = dvp
                    q = integrate(q, dv)
                res, jac = evaluate(q)
                err, steps = float(abs(res).max()), 1
        if err > NEWTON_TOL:
            try:
                newton = cl.newton_passive(evaluate, q, passive, integrate=integrate,
                                           tol=NEWTON_TOL)
            except cl.ClosureError as exc:
                if params.mechanism == "tripteron":
                    modelgen.tripteron_assembly(params, traj.q[i], variant, t=float(t[j]))
                raise WorkspaceError(f"the loops cannot be closed ({exc})",
                                     t=float(t[j])) from None
            q, jac, err = newton.q, newton.jac, newton.residual_max
            steps += newton.iterations
        if q_pred is not None and np.max(np.abs(q - q_pred)) > max_jump:
            raise _Redo
        # data holds the kinematics of q (its last evaluation): read the joint placements
        qs[j], jacs[j], trans[i], rot[i] = q, jac, trans_views, rot_views
        resid[i], iters[i] = err, steps
    out["q"][rows], out["jac"][rows] = qs, jacs


class _Redo(Exception):
    """The coarse-to-fine scheme gave up: redo the trajectory sequentially."""
