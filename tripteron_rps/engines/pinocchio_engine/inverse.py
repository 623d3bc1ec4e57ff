"""Pinocchio engine: closed-loop inverse dynamics of the Tripteron and the 3-RPS.

The mechanism is the tree of the generated URDF plus the loop closures of `modelgen`
(`closed_loop.Closure`). In this order:

1. Kinematics from the actuated coordinates only (`kinematics.positions`): Newton on the
   closure residual for the passive coordinates from the yaml's elbow branch (Tripteron)
   or the level home pose (3-RPS), warm-started along the trajectory (sequentially, or coarse
   to fine when the inputs are smooth enough), after the models' shared workspace decision
   (`tripteron_rps.workspace.check`: unreachable or singular samples are refused first).
2. qd from J_c qd = 0 and qdd from J_c qdd = -J_c' qd, the drift J_c' qd from the closure
   frames' classical accelerations after `forwardKinematics(q, qd, 0)`
   (`pinocchio_engine.kinematics.rates`).
3. M qdd + h = `rnea(q, qd, qdd)`; [S  J_c^T] [tau; lambda] = M qdd + h by least squares
   (`actuation.solve_actuation`, batched over the samples: rank, condition number, null space).
4. Joint wrenches: `rnea(q, qd, qdd, fext)` with the multipliers as external forces on both
   bodies of each closure; ``data.f[j]`` is the wrench of the parent on the child of tree joint
   j about the joint frame origin (the joint centre), rotated to world axes; a closure's wrench
   is its multiplier (`closed_loop.closure_wrench_batch`). The joint torques of that rnea
   equal S tau (checked: `tau_residual`).

The original (over-constrained) Tripteron: J_c has 10 rows of rank 7 and [S  J_c^T] (10 x 13)
rank 10, a 3-dimensional null space of self-stress couples: a pure couple along j carried by
all joints of limbs x and z (+ in x, - in z), along k by limbs x and y, along i by limbs y and
z. Hence the actuator forces and all joint forces are unique (equal to the modified
mechanism's); the moment components along a limb's own rail axis are zero; every moment
component normal to it is indeterminate (pu_x_my, ..., le_z_my), only the combinations
m_x.j + m_z.j, m_x.k + m_y.k, m_y.i + m_z.i of equally named joints and the differences between
joints of one limb (pu_x_my - ul_x_my, ...) are determined. The table gives the minimum-norm
moments (`closed_loop.min_norm_moments`: least sum of squared moment norms over the nine
joints, world axes, section-5 points; batched normal equations in `_min_norm_moments`).

Loops (for speed): no per-sample model building (`pinocchio_engine.build.engine` caches the model,
data and numpy views into it); per sample only Pinocchio calls and view gathers: the
kinematics passes, one `forwardKinematics` for the drift, `rnea` for M qdd + h, and `rnea` with
the external forces for the joint wrenches. Everything else is batched over the samples,
including the self-stress directions' wrench changes (`_tree_change`: rnea is affine in the
external forces). ``data.oMi`` is read after `computeJointJacobians` (`rnea` does not update
it); `getConstraintsJacobian` needs each constraint's `calc` first.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from tripteron_rps import progress, workspace
from tripteron_rps.columns import COLUMNS
from tripteron_rps.engines import actuation
from tripteron_rps.engines import closed_loop as cl
from tripteron_rps.engines.pinocchio_engine import build as pinocchio_state
from tripteron_rps.engines.pinocchio_engine import kinematics
from tripteron_rps.errors import WorkspaceError
from tripteron_rps.geometry.spatial import rot_to_quat

_Engine = pinocchio_state.Engine  # the engine state (tests build one from a system)
NEWTON_TOL = kinematics.NEWTON_TOL


@dataclass
class PinocchioResult:
    """Table and per-sample diagnostics of one solve.

    Attributes:
        table: Section-5 columns, shape (N, n_columns).
        q, v, a: Tree configuration, velocity, acceleration, shapes (N, nq), (N, nv), (N, nv).
        closure_residual: max |c(q)| after Newton [m or -], shape (N,).
        velocity_residual: max |J_c qd| [m/s or 1/s], shape (N,).
        newton_iterations: shape (N,).
        rank, cond: Of [S  J_c^T] per sample, shape (N,).
        constraint_rank: Rank of J_c per sample, shape (N,).
        lstsq_residual: |[S J_c^T] x - (M qdd + h)| [N, N m], shape (N,).
        tau_residual: max |rnea(q, qd, qdd, fext) - S tau| [N, N m], shape (N,).
        null_force: Original variant: max |change| of any actuator or joint force along a unit
            null-space direction [N], shape (N,) (zero for the others).
        seconds: Wall time of the sample loops and batch solves [s].
    """

    table: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    closure_residual: np.ndarray
    velocity_residual: np.ndarray
    newton_iterations: np.ndarray
    rank: np.ndarray
    cond: np.ndarray
    constraint_rank: np.ndarray
    lstsq_residual: np.ndarray
    tau_residual: np.ndarray
    null_force: np.ndarray
    seconds: float
    n_rows: int = 0
    n_unknowns: int = 0
    model: object = None  # the pinocchio.Model solved (its joint names: `engines.state`)

    def summary(self):
        """One line of the least-squares report.

        E.g. for the original Tripteron ``J_c 10 rows rank 7 (3 redundant); [S J_c^T] 10 x 13
        rank 10, null space 3; ...``.
        """
        nv = self.v.shape[1]
        crank, rank = int(self.constraint_rank.min()), int(self.rank.min())
        return (f"J_c {self.n_rows} rows rank {crank} ({self.n_rows - crank} redundant); "
                f"[S J_c^T] {nv} x {self.n_unknowns} rank {rank}, null space "
                f"{self.n_unknowns - rank}; cond <= {self.cond.max():.3g}; closure residual <= "
                f"{self.closure_residual.max():.1e}; {1e6 * self.seconds / len(self.v):.0f} "
                "us/sample")


def _tripteron_inputs(params, traj):
    axes = np.array([limb.axis for limb in params.limbs])
    b = np.array([limb.b @ limb.axis for limb in params.limbs])
    return traj.q @ axes.T - b, traj.qd @ axes.T, traj.qdd @ axes.T


def _rps_inputs(params, traj):
    lo, up = params.upper.length, params.upper.length + params.lower.length
    for k in range(3):
        bad = ~((traj.q[:, k] > lo) & (traj.q[:, k] <= up))
        if bad.any():
            i = int(np.argmax(bad))
            raise WorkspaceError(f"leg length {traj.q[i, k]:.6g} m outside ({lo:g}, {up:g}] m",
                                 t=float(traj.t[i]), limb=str(k + 1))
    return traj.q - params.upper.length, traj.qd, traj.qdd


def _wrenches(engine, kin, lam):
    """Step 4 for every sample: closure wrenches and tree-joint wrenches, world axes.

    Returns:
        (tau (N, nv) the joint torques of rnea(q, qd, qdd, fext), tree (N, n_out, 6) the
        wrenches of `out_joints` about their centres, closure (N, k, 6)).
    """
    model, data, k = engine.model, engine.data, engine.k
    rot = kin["frame_rot"]
    closure = cl.closure_wrench_batch(engine.sys.closures, rot[:, :k], rot[:, k:], lam)
    fext = engine.external_forces(kin["joint_rot"][:, :len(engine.frame_joints)], closure)
    q, v, a = kin["q"], kin["v"], kin["a"]
    n, n_out = lam.shape[0], len(engine.out_joints)
    tau, f_loc = np.zeros((n, engine.nv)), np.zeros((n, n_out, 6))
    fext_views, f_views, fext_all = engine.fext_views, engine.f_views, engine.fext
    for i in progress.iterate(range(n), "pinocchio: wrenches"):
        for view, row in zip(fext_views, fext[i], strict=True):
            view[:] = row
        tau[i] = pin.rnea(model, data, q[i], v[i], a[i], fext_all)
        f_loc[i] = f_views
    r = kin["joint_rot"][:, engine.out_pose]
    tree = np.concatenate([np.einsum("nkij,nkj->nki", r, f_loc[..., :3]),
                           np.einsum("nkij,nkj->nki", r, f_loc[..., 3:])], axis=2)
    return tau, tree, closure


def _tree_change(engine, kin, closure):
    """Change of the tree-joint wrenches when closure wrenches are added as external forces.

    rnea is affine in the external forces: data.f[j] = (I a + v x* I v of the subtree of j)
    minus the external forces on the subtree, moved to j. In world axes, about the joint
    centre o_j: delta W_j = -sum_n s_jn [F_n; M_n + (p_n - o_j) x F_n] over the closure frames n
    (origin p_n, wrench +-(F_n, M_n) on B / A), s_jn = `_Engine.subtree_sign`.

    Args:
        closure: Wrenches of A on B [N, N m], world axes, about the joint centres,
            shape ([C,] N, k, 6) (C: any leading batch, e.g. null-space directions).

    Returns:
        shape ([C,] N, n_out, 6).
    """
    per_frame = np.concatenate([closure, closure], axis=-2)  # frame n -> closure n mod k
    force = per_frame[..., :3]
    moment = per_frame[..., 3:] + np.cross(kin["frame_pos"], force)  # about the world origin
    d_force = -(engine.subtree_sign @ force)  # (J, F) @ (..., F, 3): ~15x einsum's speed
    d_moment = -(engine.subtree_sign @ moment)
    d_moment -= np.cross(kin["joint_pos"][:, engine.out_pose], d_force)  # about o_j
    return np.concatenate([d_force, d_moment], axis=-1)


def solve_detailed(params, traj, variant="modified", start=None):
    """Solve one trajectory; see `PinocchioResult`.

    Args:
        params: TripteronParams or RpsParams.
        traj: Trajectory of the same mechanism (gravity: the file's if set).
        variant: Tripteron ``"modified"`` or ``"original"`` (ignored for the 3-RPS).
        start: None, or the tree configuration (nq,) of the sample before ``traj``'s first
            (the previous chunk's last ``q``, `tripteron_rps.chunks`): sample 0 is closed from
            it instead of being assembled.

    Raises:
        WorkspaceError: unreachable or singular pose, naming the first bad sample's time.
    """
    mech = params.mechanism
    workspace.check(params, traj)  # the models' shared accept/reject decision, before any build
    params = params.with_gravity(traj.effective_gravity(params))
    variant = variant if mech == "tripteron" else "modified"
    engine = pinocchio_state.engine(params, variant)
    s, sd, sdd = (_tripteron_inputs if mech == "tripteron" else _rps_inputs)(params, traj)
    tic = time.perf_counter()
    kin = kinematics.rates(engine, kinematics.positions(engine, params, traj, variant, s, start),
                           sd, sdd)
    tau, lam, rep = actuation.solve_actuation(engine.selection, kin["jac"], kin["tau_tree"])
    tau_check, tree, closure = _wrenches(engine, kin, lam)
    n = len(traj)
    null_force = np.zeros(n)
    ee_pos, ee_rot = kin["ee_pos"], kin["ee_rot"]
    if mech == "tripteron":
        joints = np.concatenate([tree, closure], axis=1)  # (N, 9, 6): pu xyz, ul xyz, le xyz
        if rep.nullspace.shape[2]:
            joints, null_force = _min_norm_moments(engine, kin, rep, joints)
        cols = [ee_pos, tau, joints.reshape(n, -1)]
    else:
        pose = np.concatenate([ee_pos, rot_to_quat(ee_rot)], axis=1)
        d = kin["q"][:, engine.act_q] + params.upper.length
        cols = [d, pose, tau, tree.reshape(n, -1), closure.reshape(n, -1)]
    table = np.concatenate([traj.t[:, None], *cols], axis=1)
    assert table.shape[1] == len(COLUMNS[mech])
    n_rows = engine.closure_set.n_rows
    if np.all(rep.rank == 3 + n_rows):
        # [S J_c^T] has full column rank, so J_c^T has too, and sigma_min / sigma_max of J_c
        # is at least that of [S J_c^T] (a column subset): J_c's rank is n_rows at the same
        # threshold without another SVD
        crank = np.full(n, n_rows)
    else:
        sv = np.linalg.svd(kin["jac"], compute_uv=False)
        crank = np.sum(sv > 1e-10 * sv[:, :1], axis=1)  # rank of J_c, solve_actuation threshold
    seconds = time.perf_counter() - tic
    return PinocchioResult(
        table, kin["q"], kin["v"], kin["a"], kin["closure_residual"], kin["velocity_residual"],
        kin["newton_iterations"], rep.rank, rep.cond, crank, rep.residual,
        np.max(np.abs(tau_check - tau @ engine.selection.T), axis=1), null_force, seconds,
        n_rows, 3 + n_rows, engine.model)


def _min_norm_moments(engine, kin, rep, joints):
    """Original Tripteron: moments of minimum sum of squared norms over the null space.

    Each null-space direction (tau part zero: S has full column rank and is not in the range
    of J_c^T) changes the nine joint wrenches linearly (`closure_wrench_batch` of its
    multipliers, `_tree_change` for the tree joints); its force change must vanish (the forces
    are unique) and is returned as `null_force` for the tests.
    """
    n_act, k = engine.selection.shape[1], engine.k
    null = rep.nullspace  # (N, n_x, C)
    n, n_null = null.shape[0], null.shape[2]
    rot = np.broadcast_to(kin["frame_rot"], (n_null, *kin["frame_rot"].shape)).reshape(
        n_null * n, *kin["frame_rot"].shape[1:])  # all C directions in one batch
    lam = null[:, n_act:].transpose(2, 0, 1).reshape(n_null * n, -1)
    closure = cl.closure_wrench_batch(engine.sys.closures, rot[:, :k], rot[:, k:], lam)
    closure = closure.reshape(n_null, n, k, 6)
    delta = np.concatenate([_tree_change(engine, kin, closure), closure], axis=2)  # (C, N, 9, 6)
    force_change = np.maximum(np.max(np.abs(null[:, :n_act]), axis=(1, 2)),
                              np.max(np.abs(delta[..., :3]), axis=(0, 2, 3)))
    d = delta[..., 3:].reshape(n_null, n, -1).transpose(1, 2, 0)  # (N, 27, C): unit changes
    m0 = joints[..., 3:].reshape(n, -1)
    # closed_loop.min_norm_moments, batched: normal equations (the null-space moment patterns
    # are three orthogonal couples, well conditioned)
    z = -np.linalg.solve(d.transpose(0, 2, 1) @ d,
                         np.einsum("nik,ni->nk", d, m0)[..., None])[..., 0]
    moments = (m0 + np.einsum("nik,nk->ni", d, z)).reshape(joints[..., 3:].shape)
    return np.concatenate([joints[..., :3], moments], axis=2), force_change


def solve(params, traj, variant="modified"):
    """Section-5 table of a trajectory computed by Pinocchio, shape (N, len(COLUMNS)).

    Args:
        params: TripteronParams or RpsParams.
        traj: Trajectory of the same mechanism (gravity: the file's if set).
        variant: Tripteron ``"modified"`` (paper section 4) or ``"original"`` (all EE joints
            revolute; minimum-norm moments).
    """
    return solve_detailed(params, traj, variant).table
