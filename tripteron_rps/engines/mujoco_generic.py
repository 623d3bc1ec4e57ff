"""Generic MuJoCo engine: closed-loop inverse dynamics of any section-9 `Mechanism`.

The model is `mujoco_build.build` (the URDF tree, massless chains merged exactly, a site per
closure frame, no equality). Per sample, in MuJoCo's coordinates (hinge and slide values):

1. Kinematics: the actuated joints from the trajectory, the locked ones at their
   ``initial_configuration`` value, the passive ones by the shared Newton
   (`closed_loop.newton_passive`) on the shared core's closure rows
   (`closed_loop.ClosureSet.stacked_rows`) from MuJoCo's site poses (``mj_kinematics``)
   and site Jacobians (``mj_jacSite``). Sample 0 starts from the initial configuration (the
   section-9 assembly), later ones from the previous sample's second-order Taylor step.
2. Rates: J_c qd = 0 and J_c qdd + Jdot_c qd = 0 with the actuated and locked rates given
   (`closed_loop.complete_rates`), Jdot_c qd from ``mj_jacDot`` at the sites
   (`ClosureSet.drift`). Tree inverse dynamics M qdd + h from ``mj_rne`` (gravity included).
3. Forces: [S_act S_lock J_c^T] [tau; mu; lambda] = M qdd + h, batched least squares
   (`closed_loop.solve_actuation`: minimum norm when the rows are redundant; a residual
   above round-off is an error). The loop wrenches of A on B about C_B's origin are
   `closed_loop.closure_wrench_batch` of lambda.
4. Joint wrenches: each loop wrench applied to B (and its opposite to A) as
   ``xfrc_applied`` (at the bodies' CoM), qacc = qdd, ``mj_rnePostConstraint``: ``cfrc_int[b]``
   is the wrench of b's parent on b's subtree, [moment; force] in world axes about the
   subtree CoM of b's root body, moved to the joint origin (`mujoco_build.joint_origins`).
   The actuator and lock forces act between parent and child, so they are inside it.

Columns: `tripteron_rps.mechanism.output_columns`.
"""

from __future__ import annotations

import mujoco
import numpy as np

from tripteron_rps.engines import closed_loop as cl
from tripteron_rps.engines import mujoco_build
from tripteron_rps.errors import WorkspaceError
from tripteron_rps.mechanism import output_columns

#: Newton tolerances on max |closure residual| [m; weld/revolute rows -]: a few ulp of
#: metre-sized coordinates, then a looser retry should round-off keep a pose above it.
TOL_CLOSE, TOL_CLOSE_FALLBACK = 4e-15, 1e-12
#: Largest |A x - b| of the least squares relative to max(1, |b|) accepted as consistent.
TOL_CONSISTENT = 1e-9
#: Change of a column along a unit null-space direction of [S J_c^T] above which the column
#: is indeterminate (relative to max(1, |b|) at the assembled pose) [-].
TOL_INDETERMINATE = 1e-9


class Engine:
    """A compiled mechanism with its per-sample passes (cached per mechanism: `engine`)."""

    def __init__(self, mech):
        self.mech = mech
        self.mm = mm = mujoco_build.build(mech)
        self.m = m = mm.model
        self.d = mujoco.MjData(m)
        self.k = len(mm.closures)
        self._jac = np.zeros((2 * self.k, 6, m.nv))
        self._jdot = np.zeros((2 * self.k, 6, m.nv))
        self.fixed_q = m.jnt_qposadr[m.dof_jntid[mm.fixed]]
        self.lock_values = np.array([mech.initial_configuration.get(n, 0.0)
                                     for n in mech.locked])
        self.root = m.body_rootid[mm.child_body]
        self._xfrc = np.zeros((m.nbody, 6))

    # -- kinematics ------------------------------------------------------------------------
    def frames(self, q):
        """Site origins (2k, 3) [m], axes (2k, 3, 3) and Jacobians (2k, 6, nv) at qpos `q`."""
        m, d, jac = self.m, self.d, self._jac
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        for i, s in enumerate(self.mm.sites):
            mujoco.mj_jacSite(m, d, jac[i, :3], jac[i, 3:], s)
        return d.site_xpos[self.mm.sites], d.site_xmat[self.mm.sites].reshape(-1, 3, 3), jac

    def evaluate(self, q):
        """Closure residual c (m,) and Jacobian J_c (m, nv) at qpos `q` (the core's rows)."""
        return self.mm.rows.stacked_rows(*self.frames(q))

    def close(self, q, t):
        """Newton solve of the closures for the passive coordinates (the others as in q)."""
        for tol in (TOL_CLOSE, TOL_CLOSE_FALLBACK):
            try:
                return cl.newton_passive(self.evaluate, q, self.mm.passive, tol=tol,
                                         max_iter=30)
            except cl.ClosureError as exc:
                error = exc
        raise WorkspaceError(f"MuJoCo loop closure failed: {error}", t=t) from None

    def drift(self, qd):
        """Jdot_c qd (m,) at the state in `self.d` (positions and Jacobians of `frames`)."""
        m, d, k, jdot = self.m, self.d, self.k, self._jdot
        d.qvel[:] = qd
        mujoco.mj_comVel(m, d)
        for i, (s, b) in enumerate(zip(self.mm.sites, self.mm.site_body, strict=True)):
            mujoco.mj_jacDot(m, d, jdot[i, :3], jdot[i, 3:], d.site_xpos[s], b)
        acc = np.dot(jdot, qd)  # (2k, 6)
        rot = d.site_xmat[self.mm.sites].reshape(-1, 3, 3)
        jac = self._jac
        return self.mm.rows.drift(rot[:k], jac[:k], acc[:k], rot[k:], jac[k:], acc[k:], qd)

    def start(self, a0, t0):
        """Closed configuration at the first sample: initial configuration, actuated at a0."""
        q = self.mm.qpos(self.mech.initial_configuration)
        q[self.fixed_q] = np.concatenate([a0, self.lock_values])
        return self.close(q, t0)

    def kinematics(self, traj):
        """Pass 1: closed q, qd, qdd, J_c and M qdd + h of every sample.

        Returns:
            dict of arrays: ``q`` (N, nq), ``qd``, ``qdd``, ``tau_tree`` (N, nv), ``jac``
            (N, m, nv), ``residual`` (N,) max |c|.
        """
        m, d, mm = self.m, self.d, self.mm
        n, n_lock = traj.t.size, self.lock_values.size
        zeros = np.zeros(n_lock)
        q_all = np.zeros((n, m.nq))
        qd_all, qdd_all, tau = (np.zeros((n, m.nv)) for _ in range(3))
        jac_all = np.zeros((n, mm.rows.n_rows, m.nv))
        residual = np.zeros(n)
        tree = np.zeros(m.nv)
        for i in range(n):
            t = float(traj.t[i])
            if i == 0:
                sol = self.start(traj.q[0], t)
            else:
                h = t - float(traj.t[i - 1])
                q = q_all[i - 1] + h * qd_all[i - 1] + 0.5 * h * h * qdd_all[i - 1]
                q[self.fixed_q[:traj.q.shape[1]]] = traj.q[i]
                sol = self.close(q, t)
            jac = sol.jac
            qd = cl.complete_rates(jac, mm.fixed, mm.passive, np.concatenate([traj.qd[i], zeros]))
            bias = self.drift(qd)
            qdd = cl.complete_rates(jac, mm.fixed, mm.passive,
                                    np.concatenate([traj.qdd[i], zeros]), bias=bias)
            d.qacc[:] = qdd
            mujoco.mj_rne(m, d, 1, tree)
            q_all[i], qd_all[i], qdd_all[i], tau[i] = sol.q, qd, qdd, tree
            jac_all[i], residual[i] = jac, sol.residual_max
        return {"q": q_all, "qd": qd_all, "qdd": qdd_all, "tau_tree": tau, "jac": jac_all,
                "residual": residual}

    # -- dynamics --------------------------------------------------------------------------
    def apply_loops(self, loops):
        """Put the loop wrenches (k, 6) (A on B about C_B's origin) into ``xfrc_applied``.

        MuJoCo applies ``xfrc_applied`` [force; torque] at each body's CoM ``xipos``; needs the
        positions of `frames` in `self.d`.
        """
        d, k = self.d, self.k
        xfrc = self._xfrc
        xfrc[:] = 0.0
        centre = d.site_xpos[self.mm.sites[k:]]  # C_B origins (= C_A's when closed)
        body_a, body_b = self.mm.site_body[:k], self.mm.site_body[k:]
        force, moment = loops[:, :3], loops[:, 3:]
        np.add.at(xfrc, body_b, np.concatenate(
            [force, cl.shift_moment(force, moment, centre, d.xipos[body_b])], axis=1))
        np.add.at(xfrc, body_a, -np.concatenate(
            [force, cl.shift_moment(force, moment, centre, d.xipos[body_a])], axis=1))
        d.xfrc_applied[:] = xfrc

    def joint_wrenches(self, q, qd, qdd, loops):
        """Tree joint wrenches, parent on child, world axes, about the joint origins.

        Args:
            q, qd, qdd: One sample's state (nq,), (nv,), (nv,).
            loops: Loop wrenches (k, 6) [N, N m].

        Returns:
            shape (n_joints, 6): [fx, fy, fz, mx, my, mz] [N, N m].
        """
        m, d, mm = self.m, self.d, self.mm
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        d.qvel[:] = qd
        mujoco.mj_comVel(m, d)
        d.qacc[:] = qdd
        self.apply_loops(loops)
        mujoco.mj_rnePostConstraint(m, d)
        d.xfrc_applied[:] = 0.0
        cfrc = d.cfrc_int[mm.child_body]
        out = np.empty((mm.child_body.size, 6))
        out[:, :3] = cfrc[:, 3:]
        out[:, 3:] = cl.shift_moment(cfrc[:, 3:], cfrc[:, :3], d.subtree_com[self.root],
                                     mujoco_build.joint_origins(mm, d))
        return out

    def forces(self, kin, traj):
        """Pass 2: [tau; mu; lambda] by least squares, loop and joint wrenches.

        Returns:
            (x (N, n_fixed + m), loops (N, k, 6), joints (N, n_joints, 6), report).
        """
        mm = self.mm
        x_fixed, lam, report = cl.solve_actuation(mm.selection, kin["jac"], kin["tau_tree"])
        scale = np.maximum(1.0, np.abs(kin["tau_tree"]).max(axis=1))
        bad = report.residual > TOL_CONSISTENT * scale
        if bad.any():
            i = int(np.argmax(bad))
            raise WorkspaceError(
                f"the actuators and closures cannot produce the motion: |[S J^T] x - b| = "
                f"{report.residual[i]:.3g} (|b| = {scale[i]:.3g})", t=float(traj.t[i]))
        n = traj.t.size
        rot = np.empty((n, 2 * self.k, 3, 3))
        for i in range(n):
            self.frames(kin["q"][i])
            rot[i] = self.d.site_xmat[mm.sites].reshape(-1, 3, 3)
        loops = cl.closure_wrench_batch(mm.closures, rot[:, :self.k], rot[:, self.k:], lam)
        joints = np.stack([self.joint_wrenches(kin["q"][i], kin["qd"][i], kin["qdd"][i],
                                               loops[i]) for i in range(n)])
        return x_fixed, lam, loops, joints, report

    def run(self, traj):
        """The section-9 table (N, len(output_columns)) and a per-sample report dict."""
        kin = self.kinematics(traj)
        x_fixed, _lam, loops, joints, report = self.forces(kin, traj)
        n, n_act = traj.t.size, len(self.mech.actuated)
        table = np.concatenate([traj.t[:, None], traj.q, x_fixed[:, :n_act],
                                joints.reshape(n, -1), loops.reshape(n, -1),
                                x_fixed[:, n_act:]], axis=1)
        rep = {"residual": kin["residual"], "rank": report.rank, "cond": report.cond,
               "lsq": report.residual}
        return table, rep


_CACHE = {}


def engine(mech):
    """The cached `Engine` of a mechanism (keyed on its URDF text and yaml contents)."""
    key = (mech.urdf_text, repr(mech))
    if key not in _CACHE:
        if len(_CACHE) > 8:
            _CACHE.clear()
        _CACHE[key] = Engine(mech)
    return _CACHE[key]


def solve(mech, traj):
    """MuJoCo closed-loop inverse dynamics of a trajectory of a section-9 mechanism.

    Args:
        mech: The `Mechanism`.
        traj: Trajectory with ``t`` (N,) [s] and ``q``, ``qd``, ``qdd`` (N, n_actuated) in
            ``mech.actuated`` order [rad or m, /s, /s^2].

    Returns:
        Array (N, len(output_columns(mech))) in that column order (module docstring).

    Raises:
        WorkspaceError: a sample cannot be closed, or the forces are inconsistent (time).
    """
    table, _ = engine(mech).run(traj)
    assert table.shape[1] == len(output_columns(mech))
    return table
