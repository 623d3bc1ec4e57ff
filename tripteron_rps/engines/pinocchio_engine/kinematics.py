"""Pinocchio engine, steps 1 and 2: closed configurations and rates of a trajectory.

From the actuated coordinates only (Tripteron sliders p_i = r.e_i - b_i.e_i, 3-RPS prismatic
s_k = d_k - L_upper), Newton on the closure residual c(q) = 0 for the passive coordinates
(`closed_loop.newton_passive`), from the yaml's elbow branch (Tripteron,
`modelgen.tripteron_assembly`) or the level home pose (3-RPS, continued in small steps to the
first sample). Then, for speed, without per-sample model work
(`pinocchio_engine.build.Engine`):

* Sequential pass (`sequential._sequential`): each sample is warm-started from a cubic Lagrange
  extrapolation of the previous solutions (`_predict`, error O(dt^4)); one step with the
  equally extrapolated J_c from the residual at the prediction, then c and the exact J_c
  (`Engine.evaluate`: `getFrameJacobian`, LOCAL_WORLD_ALIGNED), and Newton only if c is still
  above `NEWTON_TOL`.
* Coarse to fine (`_coarse_to_fine`, when the inputs are smooth at a coarse stride,
  `_stride`): the sequential pass on samples 0 .. 3 stride and every stride-th sample, then
  the midpoints of the solved samples, level by level (`_refine`): q and J_c interpolated
  through the `INTERP_POINTS` nearest solved samples, and per sample only Pinocchio's
  kinematics (`forwardKinematics` for the residual at the prediction,
  `computeJointJacobians` for the joint placements and ``data.J`` at the corrected q); frames,
  residuals, J_c and Newton steps batched over the samples. A sample still above
  `NEWTON_TOL` after `REFINE_STEPS` gets `newton_passive`; if that fails, or anything in the
  coarse pass does, the whole trajectory is redone sequentially, so errors name the first bad
  sample exactly as the sequential pass does.

`pinocchio.solve_detailed` has refused unreachable or singular samples before (the models'
shared decision, `tripteron_rps.workspace.check`). Step 2 (`rates`): qd from
J_c qd = 0, qdd from J_c qdd = -J_c' qd (`actuation.complete_rates`, batched), the drift
J_c' qd from each closure frame's classical acceleration at qdd = 0 (`_frame_drift`, from
``data.v``, ``data.a`` after `forwardKinematics(q, qd, 0)`), and M qdd + h = `rnea`.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from tripteron_rps import progress
from tripteron_rps.engines import actuation
from tripteron_rps.engines import closed_loop as cl
from tripteron_rps.engines.pinocchio_engine.sequential import (
    NEWTON_TOL,
    PREDICT_POINTS,
    QUASI_MAX_STEP,
    _allocate,
    _Redo,
    _sequential,
    extrapolation_weights,
    lagrange,
)
from tripteron_rps.errors import WorkspaceError

STRIDES = (16, 8, 4, 2)  # coarse strides tried, largest first
#: [m] largest cubic extrapolation error of the inputs at the coarse stride: far inside
#: Newton's basin (the elbow branches are ~0.1-1 rad apart), so the coarse samples stay in
#: their branch; a coarse Newton correction above `STRIDE_JUMP` [m, rad, -] (near a singular
#: pose, where the basin shrinks) makes the whole trajectory sequential instead.
STRIDE_TOL = 1e-4
STRIDE_JUMP = 1e-2
MIN_COARSE = 8  # coarse samples at least
REFINE_STEPS = 3  # batched Newton steps of a refined sample (the first with interpolated J_c)
INTERP_POINTS = 6  # solved neighbours in the interpolation of a refined sample (quintic)


def _stride(t, s):
    """Coarse stride of `_coarse_to_fine`: 1 means sequential.

    The largest of `STRIDES` at which the inputs' cubic extrapolation stays within
    `STRIDE_TOL`, with at least `MIN_COARSE` coarse samples.
    """
    n = t.size
    for stride in STRIDES:
        rows = _coarse_rows(n, stride)
        if rows.size < MIN_COARSE:
            continue
        idx, w = extrapolation_weights(t[rows])
        sc = s[rows]
        pred = np.einsum("np,npk->nk", w[PREDICT_POINTS:], sc[idx[PREDICT_POINTS:]])
        if np.max(np.abs(pred - sc[PREDICT_POINTS:])) <= STRIDE_TOL:
            return stride
    return 1


def _coarse_rows(n, stride):
    return np.unique(np.r_[np.arange(0, n, stride), n - 1])


def _coarse_to_fine(eng, params, traj, variant, s, stride, out, start=None):
    """The sequential pass on every stride-th sample, then the midpoints level by level."""
    n, big = len(traj), PREDICT_POINTS
    # samples 0 .. 3 stride sequentially, so that every later coarse sample has a cubic
    # prediction from coarse samples (and its Newton correction can be bounded)
    prefix = np.arange((big - 1) * stride + 1)
    coarse = _coarse_rows(n, stride)
    try:
        _sequential(eng, params, traj, variant, s, prefix, out, start=start)
        _sequential(eng, params, traj, variant, s, coarse, out, max_jump=STRIDE_JUMP,
                    first=big)
    except WorkspaceError:
        raise _Redo from None  # the first bad sample may lie between coarse samples
    solved = np.zeros(n, dtype=bool)
    solved[prefix], solved[coarse] = True, True
    while True:
        rows = np.flatnonzero(solved)
        gap = np.diff(rows) >= 2
        if not gap.any():
            return
        new = (rows[:-1][gap] + rows[1:][gap]) // 2
        _refine(eng, traj, s, rows, new, out)
        solved[new] = True


def _batch_step(eng, q, jac, res):
    """One Newton step of each sample, batched: q (M, nq), J_c (M, m, nv), c (M, m).

    Returns:
        (q (M, nq) after the step, ok (M,): the step is finite and within `QUASI_MAX_STEP`;
        a sample that is not ok keeps its q).
    """
    model, passive = eng.model, eng.sys.passive
    jp = jac[:, :, passive]
    if jp.shape[1] != jp.shape[2]:  # original Tripteron: normal equations (cond ~20)
        res, jp = np.einsum("nmp,nm->np", jp, res), np.einsum("nmp,nmq->npq", jp, jp)
    try:
        dvp = -np.linalg.solve(jp, res[..., None])[..., 0]
    except np.linalg.LinAlgError:
        raise _Redo from None
    ok = np.isfinite(dvp).all(axis=1) & (np.sum(dvp**2, axis=1) <= QUASI_MAX_STEP**2)
    dv = np.zeros((q.shape[0], eng.nv))
    dv[:, passive] = np.where(ok[:, None], dvp, 0.0)
    if model.nq == model.nv:
        return q + dv, ok
    return np.array([pin.integrate(model, x, y) for x, y in zip(q, dv, strict=True)]), ok


def _closed_kinematics(eng, q):
    """Joint placements, closure residual and exact J_c at the configurations q (M, nq).

    Per sample `computeJointJacobians` and three view gathers (joint axes and origins,
    ``data.J``); frames, residual and J_c batched.

    Returns:
        (rot (M, J, 3, 3), trans (M, J, 3), c (M, m), J_c (M, m, nv)).
    """
    model, data, m_new = eng.model, eng.data, q.shape[0]
    n_j = len(eng.joints)
    rot, trans = np.zeros((m_new, n_j, 3, 3)), np.zeros((m_new, n_j, 3))
    world = np.zeros((m_new, 6, eng.nv))
    rot_views, trans_views, world_jac = eng.rot_views, eng.trans_views, eng.world_jac
    for j in range(m_new):
        pin.computeJointJacobians(model, data, q[j])
        rot[j], trans[j], world[j] = rot_views, trans_views, world_jac
    f_rot, f_pos = eng.frame_poses(rot, trans)
    res, jac = eng.closure_set.batch_rows(f_pos, f_rot, eng.frame_jacobians(world, f_pos))
    return rot, trans, res, jac


def _refine(eng, traj, s, rows, new, out):
    """Solve the samples `new` from cubic interpolation of the solved samples `rows`.

    Batched over the samples: prediction of q and J_c (Lagrange through the four nearest
    solved samples), frames and residual at the prediction, one step with the predicted J_c,
    then up to `REFINE_STEPS` - 1 Newton steps with the exact J_c (`_closed_kinematics`) until
    every residual is within `NEWTON_TOL`. Per sample only `forwardKinematics` /
    `computeJointJacobians` and view gathers. A sample still open after that gets
    `newton_passive` from its prediction.
    """
    model, data = eng.model, eng.data
    half = INTERP_POINTS // 2
    first = np.clip(np.searchsorted(rows, new) - half, 0, rows.size - INTERP_POINTS)
    nodes = rows[first[:, None] + np.arange(INTERP_POINTS)]  # (M, P) nearest solved samples
    w = lagrange(traj.t[nodes], traj.t[new])
    q_pred = (w[:, None] @ out["q"][nodes])[:, 0]
    shape = out["jac"].shape[1:]
    jac_pred = (w[:, None] @ out["jac"][nodes].reshape(new.size, w.shape[1], -1)).reshape(
        new.size, *shape)
    q_pred[:, eng.act_q] = s[new]
    n_fj = len(eng.frame_joints)
    rot, trans = np.zeros((new.size, n_fj, 3, 3)), np.zeros((new.size, n_fj, 3))
    rot_views, trans_views = eng.frame_rot_views_j, eng.frame_trans_views
    lie = model.nq != model.nv
    for j in range(new.size):
        if lie:  # unit quaternion of the free flyer (`_predict`)
            q_pred[j] = pin.normalize(model, q_pred[j])
        pin.forwardKinematics(model, data, q_pred[j])
        rot[j], trans[j] = rot_views, trans_views
    f_rot, f_pos = eng.frame_poses(rot, trans)
    q, _ = _batch_step(eng, q_pred, jac_pred, eng.closure_set.batch_residual(f_pos, f_rot))
    todo = np.arange(new.size)  # positions in `new` not yet converged
    for step in range(1, REFINE_STEPS + 1):
        rot, trans, res, jac = _closed_kinematics(eng, q[todo])
        err = np.abs(res).max(axis=1)
        i = new[todo]
        out["q"][i], out["jac"][i], out["trans"][i], out["rot"][i] = q[todo], jac, trans, rot
        out["closure_residual"][i], out["newton_iterations"][i] = err, step
        open_ = ~(err <= NEWTON_TOL)
        todo, res, jac = todo[open_], res[open_], jac[open_]
        if not todo.size or step == REFINE_STEPS:
            break
        q[todo], ok = _batch_step(eng, q[todo], jac, res)
        todo = todo[ok] if ok.all() else todo  # a rejected step: newton_passive below
    for j in todo:  # rare: Newton from the prediction (clipped steps)
        try:
            newton = cl.newton_passive(eng.evaluate, q_pred[j].copy(), eng.sys.passive,
                                       integrate=eng.integrate, tol=NEWTON_TOL)
        except cl.ClosureError:
            raise _Redo from None
        i = new[j]
        out["q"][i], out["jac"][i] = newton.q, newton.jac
        out["trans"][i], out["rot"][i] = eng.trans_views, eng.rot_views
        out["closure_residual"][i], out["newton_iterations"][i] = (newton.residual_max,
                                                                  newton.iterations)


def positions(eng, params, traj, variant, s, start=None):
    """Step 1 for every sample: closed configurations, J_c and the poses.

    Args:
        s: Actuated coordinates [m], shape (N, 3).
        start: None (assemble sample 0), or a closed configuration near sample 0 to continue
            from (`_start`).

    Returns:
        dict: ``q`` (N, nq), ``jac`` J_c (N, m, nv), ``joint_rot`` (N, J, 3, 3), ``joint_pos``
        (N, J, 3) the world placements of `pinocchio_engine.build.Engine.joints`, ``frame_rot``,
        ``frame_pos`` those of the closure frames (N, 2k, ...), ``ee_rot``, ``ee_pos`` the
        end-effector frame's,
        ``closure_residual`` and ``newton_iterations`` (N,), ``stride`` (1: sequential).
    """
    n = len(traj)
    out = _allocate(eng, n)
    stride = _stride(traj.t, s)
    if stride > 1:
        try:
            _coarse_to_fine(eng, params, traj, variant, s, stride, out, start)
        except _Redo:
            out, stride = _allocate(eng, n), 1
    if stride == 1:
        _sequential(eng, params, traj, variant, s, np.arange(n), out, start=start)
    rot, trans = out.pop("rot"), out.pop("trans")
    out["frame_rot"], out["frame_pos"] = eng.frame_poses(rot, trans)
    out["ee_rot"], out["ee_pos"] = eng.ee_pose(rot, trans)
    out.update(joint_rot=rot, joint_pos=trans, stride=stride)
    return out


def _frame_drift(eng, kin, vel, acc):
    """Closure frames' drift and angular velocity from their joints' motions, world axes.

    The drift is [classical acceleration; angular acceleration] at qdd = 0.

    Args:
        vel, acc: ``data.v[j]``, ``data.a[j]`` of `pinocchio_engine.build.Engine.frame_joints` after
            ``forwardKinematics(q, qd, 0)`` (joint frame, about its origin), shape (N, J, 6).

    Returns:
        (drift (N, 2k, 6) [m/s^2, rad/s^2], omega (N, 2k, 3) [rad/s]): at the frame origin t
        (in the joint frame) a = a_j + alpha x t, v = v_j + omega x t, classical acceleration
        a + omega x v (as `getFrameClassicalAcceleration`), rotated by the joint's axes.
    """
    slot = eng.frame_slot
    t = np.array([tr for _, tr in eng.frame_in_joint])  # (2k, 3) [m]
    v, om = vel[:, slot, :3], vel[:, slot, 3:]
    a, al = acc[:, slot, :3], acc[:, slot, 3:]
    v_t = v + np.cross(om, t)
    classical = a + np.cross(al, t) + np.cross(om, v_t)
    r = kin["joint_rot"][:, slot]  # (N, 2k, 3, 3) joint axes in world
    drift = np.concatenate([np.einsum("nfij,nfj->nfi", r, classical),
                            np.einsum("nfij,nfj->nfi", r, al)], axis=2)
    return drift, np.einsum("nfij,nfj->nfi", r, om)


def rates(eng, kin, sd, sdd):
    """Step 2 and M qdd + h: qd, then the drift J_c' qd, qdd, then rnea.

    qd and qdd are batched (`actuation.complete_rates`); the drift takes one loop of
    forward kinematics and batched frame algebra (`_frame_drift`); rnea runs per sample.
    """
    model, data, k, zeros = eng.model, eng.data, eng.k, eng.zeros
    act, pas = eng.sys.actuated, eng.sys.passive
    q = kin["q"]
    n, n_j = q.shape[0], len(eng.frame_joints)
    v = actuation.complete_rates(kin["jac"], act, pas, sd)
    vel, acc = np.zeros((n, n_j, 6)), np.zeros((n, n_j, 6))
    v_views, a_views = eng.v_views, eng.a_views
    for i in progress.iterate(range(n), "pinocchio: drift"):
        pin.forwardKinematics(model, data, q[i], v[i], zeros)
        vel[i], acc[i] = v_views, a_views
    frame_drift, omega = _frame_drift(eng, kin, vel, acc)
    rot = kin["frame_rot"]
    drift = eng.closure_set.drift_batch(rot[:, :k], frame_drift[:, :k], omega[:, :k],
                                        rot[:, k:], frame_drift[:, k:], omega[:, k:])
    a = actuation.complete_rates(kin["jac"], act, pas, sdd, bias=drift)
    tau_tree = np.zeros((n, eng.nv))
    for i in progress.iterate(range(n), "pinocchio: rnea"):
        tau_tree[i] = pin.rnea(model, data, q[i], v[i], a[i])
    kin.update(v=v, a=a, tau_tree=tau_tree, velocity_residual=np.abs(
        np.einsum("nmv,nv->nm", kin["jac"], v)).max(axis=1))
    return kin
