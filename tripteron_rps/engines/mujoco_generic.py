"""Generic MuJoCo engine: closed-loop inverse dynamics of any section-9 `Mechanism`.

The model is `mujoco_build.build` (the URDF tree, massless chains merged exactly, a site per
closure frame, no equality). Every solve is the shared core's (`tripteron_rps.closed_loop`),
fed with MuJoCo's kinematics and dynamics; per sample, in MuJoCo's coordinates:

1. Kinematics: the actuated joints from the trajectory, the passive ones by the core's
   Newton (`closed_loop.newton`) on its closure rows (`closed_loop.closure_rows`) from
   MuJoCo's site poses (``mj_kinematics``) and site Jacobians (``mj_jacSite``), plus the
   lock rows q_j = q_j0. Sample 0 starts from the initial configuration (the section-9
   assembly), later ones from the previous sample's second-order Taylor step.
2. Rates: J qd = 0 and J qdd + drift = 0 with the actuated rates given
   (`closed_loop.rates`); the drift from the sites' classical accelerations at qdd = 0,
   ``mj_jacDot`` times qd (`closed_loop.closure_drift`). Tree inverse dynamics
   b = M qdd + h from ``mj_rne`` (gravity included).
3. Forces: [S J^T] [tau; lambda] = b (`closed_loop.solve_forces`: minimum norm, consistency
   gate, unique tau); the loop wrench of A on B about C_B's origin is
   `closed_loop.wrench_map` times lambda, the locks' reactions are their multipliers.
4. Joint wrenches: each loop wrench applied to B (and its opposite to A) as
   ``xfrc_applied`` (at the bodies' CoM), qacc = qdd, ``mj_rnePostConstraint``: ``cfrc_int[b]``
   is the wrench of b's parent on b's subtree, [moment; force] in world axes about the
   subtree CoM of b's root body, moved to the joint origin (`mujoco_build.joint_origins`).
   Actuator and lock forces act between parent and child, so they are part of it.

Columns: `tripteron_rps.mechanism.output_columns`.
"""

from __future__ import annotations

import mujoco
import numpy as np

from tripteron_rps import closed_loop as cl
from tripteron_rps.engines import mujoco_build
from tripteron_rps.errors import WorkspaceError
from tripteron_rps.mechanism import structure
from tripteron_rps.mechanism.description import effective_gravity, output_columns

#: Newton tolerance on every closure and lock row [m or rad] (the Pinocchio engine's).
NEWTON_TOL = 1e-12


def _shift(force, moment, src, dst):
    """Moment about `dst` of a wrench given about `src`: m + (src - dst) x f, shape (n, 3)."""
    r = src - dst
    return moment + np.stack([r[:, 1] * force[:, 2] - r[:, 2] * force[:, 1],
                              r[:, 2] * force[:, 0] - r[:, 0] * force[:, 2],
                              r[:, 0] * force[:, 1] - r[:, 1] * force[:, 0]], axis=1)


class Engine:
    """A compiled mechanism with the core's model interface (`mechanism.structure`).

    Attributes (besides `mujoco_build.MjMechanism`'s, exposed as ``act``, ``free``, ...):
        m, d: The MuJoCo model and its data.
        q_lock: Locked values [rad or m] (from the initial configuration).
    """

    def __init__(self, mech, gravity):
        self.mech = mech
        self.mm = mm = mujoco_build.build(mech, gravity)
        self.m = m = mm.model
        self.d = mujoco.MjData(m)
        self.act, self.free, self.selection = mm.act, mm.free, mm.selection
        self.coord_names, self.prismatic, self.q_init = mm.coord_names, mm.prismatic, mm.q_init
        self.q_lock = mm.q_init[mm.locked].copy()
        self.kinds = [c.kind for c in mech.closures]
        self.rows = [cl.ROWS[k] for k in self.kinds]
        self.k = len(self.kinds)
        self._jac = np.zeros((2 * self.k, 6, m.nv))
        self._jdot = np.zeros((2 * self.k, 6, m.nv))
        self._lock_rows = np.zeros((mm.locked.size, m.nv))
        self._lock_rows[np.arange(mm.locked.size), mm.locked] = 1.0
        self.root = m.body_rootid[mm.child_body]
        self._xfrc = np.zeros((m.nbody, 6))

    # -- kinematics ------------------------------------------------------------------------
    def frame_pairs(self, q, qd=None):
        """(Frame A, Frame B) per closure at qpos q (with ``acc`` at qdd = 0 when qd given)."""
        m, d, jac, k = self.m, self.d, self._jac, self.k
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        sites = self.mm.sites
        for i, s in enumerate(sites):
            mujoco.mj_jacSite(m, d, jac[i, :3], jac[i, 3:], s)
        acc = [None] * (2 * k)
        if qd is not None:
            d.qvel[:] = qd
            mujoco.mj_comVel(m, d)
            jdot = self._jdot
            for i, (s, b) in enumerate(zip(sites, self.mm.site_body, strict=True)):
                mujoco.mj_jacDot(m, d, jdot[i, :3], jdot[i, 3:], d.site_xpos[s], b)
            acc = list(np.dot(jdot, qd))
        pos, rot = d.site_xpos[sites].copy(), d.site_xmat[sites].reshape(-1, 3, 3).copy()
        frames = [cl.Frame(rot[i], pos[i], jac[i].copy(), acc[i]) for i in range(2 * k)]
        return list(zip(frames[:k], frames[k:], strict=True))

    def constraints(self, q, pairs=None):
        """c(q) and J (rows: closures in yaml order, then the locks)."""
        pairs = self.frame_pairs(q) if pairs is None else pairs
        cs, js = [], []
        for kind, (fa, fb) in zip(self.kinds, pairs, strict=True):
            r, j = cl.closure_rows(kind, fa, fb)
            cs.append(r)
            js.append(j)
        cs.append(q[self.mm.locked] - self.q_lock)
        js.append(self._lock_rows)
        return np.concatenate(cs), np.concatenate(js)

    def drift(self, qd, pairs):
        """Drift of every row (locks: 0) from frames with accelerations."""
        parts = [cl.closure_drift(kind, fa, fb, qd)
                 for kind, (fa, fb) in zip(self.kinds, pairs, strict=True)]
        return np.concatenate(parts + [np.zeros(self.q_lock.size)])

    def closure_residuals(self, res):
        """Max |c| per closure (yaml order) from the stacked residual."""
        out, k = [], 0
        for n in self.rows:
            out.append(float(np.abs(res[k:k + n]).max()))
            k += n
        return out

    def close(self, q0, t=None):
        """Newton from q0 (actuated coordinates as given); WorkspaceError naming closures."""
        result = cl.newton(self.constraints, q0, self.free, tol=NEWTON_TOL)
        if result.residual_max > NEWTON_TOL:
            bad = [f"closure {c.index} ({c.frame_a} -> {c.frame_b}, {c.kind}) residual "
                   f"{r:.3g}" for c, r in zip(self.mech.closures,
                                              self.closure_residuals(result.res), strict=True)
                   if r > NEWTON_TOL]
            raise WorkspaceError("the loops cannot be closed: " + "; ".join(
                bad or [f"locks residual {result.residual_max:.3g}"]), t=t)
        return result

    # -- dynamics --------------------------------------------------------------------------
    def loop_wrenches(self, lam, pairs):
        """Loop wrenches (k, 6): A on B, world axes, about C_B's origin [N, N m]."""
        out, k = np.zeros((self.k, 6)), 0
        for n, (kind, (fa, fb)) in enumerate(zip(self.kinds, pairs, strict=True)):
            out[n] = cl.wrench_map(kind, fa, fb) @ lam[k:k + cl.ROWS[kind]]
            k += cl.ROWS[kind]
        return out

    def joint_wrenches(self, qdd, loops):
        """Tree joint wrenches, parent on child, world axes, about the joint origins.

        Needs positions and velocities in `self.d` (`frame_pairs` with qd).

        Args:
            qdd: The sample's accelerations (nv,).
            loops: Loop wrenches (k, 6) [N, N m].

        Returns:
            shape (n_joints, 6) in URDF order: [fx, fy, fz, mx, my, mz] [N, N m].
        """
        m, d, mm, k = self.m, self.d, self.mm, self.k
        xfrc = self._xfrc
        xfrc[:] = 0.0
        if k:  # [force; torque] at each body's CoM xipos
            centre = d.site_xpos[mm.sites[k:]]  # C_B origins (= C_A's when closed)
            body_a, body_b = mm.site_body[:k], mm.site_body[k:]
            force, moment = loops[:, :3], loops[:, 3:]
            np.add.at(xfrc, body_b, np.concatenate(
                [force, _shift(force, moment, centre, d.xipos[body_b])], axis=1))
            np.add.at(xfrc, body_a, -np.concatenate(
                [force, _shift(force, moment, centre, d.xipos[body_a])], axis=1))
        d.xfrc_applied[:] = xfrc
        d.qacc[:] = qdd
        mujoco.mj_rnePostConstraint(m, d)
        d.xfrc_applied[:] = 0.0
        cfrc = d.cfrc_int[mm.child_body]
        out = np.empty((mm.child_body.size, 6))
        out[:, :3] = cfrc[:, 3:]
        out[:, 3:] = _shift(cfrc[:, 3:], cfrc[:, :3], d.subtree_com[self.root],
                            mujoco_build.joint_origins(mm, d))
        return out

    def sample(self, q, qd_act, qdd_act, t=None):
        """Rates, forces and wrenches at one closed configuration q.

        Returns:
            (qd, qdd, ForceSolution, joint wrenches (n_joints, 6) URDF order, loop wrenches
            (k, 6)).
        """
        pairs = self.frame_pairs(q)
        _, jac = self.constraints(q, pairs)
        measure = cl.singularity_measure(jac[:, self.free])
        if measure < cl.SINGULAR_RTOL:
            raise WorkspaceError(f"singular pose: the passive block's s_min/s_max = "
                                 f"{measure:.3g} < {cl.SINGULAR_RTOL:g}", t=t)
        try:
            qd = cl.rates(jac, self.act, self.free, qd_act)
            pairs = self.frame_pairs(q, qd)
            qdd = cl.rates(jac, self.act, self.free, qdd_act, bias=self.drift(qd, pairs))
            self.d.qacc[:] = qdd
            b = np.zeros(self.m.nv)
            mujoco.mj_rne(self.m, self.d, 1, b)
            sol = cl.solve_forces(self.selection, jac, b)
        except cl.ClosedLoopError as exc:
            raise WorkspaceError(str(exc), t=t) from None
        loops = self.loop_wrenches(sol.lam, pairs)
        return qd, qdd, sol, self.joint_wrenches(qdd, loops), loops

    def run(self, traj, states=None):
        """The section-9 table of a trajectory, shape (N, len(output_columns)).

        Args:
            traj: The trajectory (`solve`).
            states: None, or a dict that receives the closed states ``q``, ``qd``, ``qdd``
                (N, nv) in MuJoCo's coordinates (for the forward checks).
        """
        n_loop = sum(self.rows)
        out = np.empty((len(traj.t), len(output_columns(self.mech))))
        if states is not None:
            for key in ("q", "qd", "qdd"):
                states[key] = np.empty((len(traj.t), self.m.nv))
        q = qd = qdd = None
        for i, t in enumerate(traj.t):
            if q is None:
                guess = self.q_init.copy()
            else:  # second-order predictor from the previous sample
                dt = t - traj.t[i - 1]
                guess = q + qd * dt + 0.5 * qdd * dt * dt
            guess[self.act] = traj.q[i]
            q = self.close(guess, t=t).q
            if i == 0:
                structure.require_determined(self.mech, structure.structure(self, q))
            qd, qdd, sol, wrenches, loops = self.sample(q, traj.qd[i], traj.qdd[i], t=t)
            if states is not None:
                states["q"][i], states["qd"][i], states["qdd"][i] = q, qd, qdd
            out[i] = np.concatenate([[t], traj.q[i], sol.tau, wrenches.ravel(), loops.ravel(),
                                     sol.lam[n_loop:]])
        return out


_CACHE = {}


def engine(mech, gravity=None):
    """The cached `Engine` of a mechanism under a gravity (default the mechanism's)."""
    g = np.asarray(mech.gravity if gravity is None else gravity, dtype=float)
    key = (mech.urdf_text, repr(mech), tuple(g.tolist()))  # repr: the yaml's contents
    if key not in _CACHE:
        if len(_CACHE) > 8:
            _CACHE.clear()
        _CACHE[key] = Engine(mech, g)
    return _CACHE[key]


def solve(mech, traj):
    """MuJoCo closed-loop inverse dynamics of a trajectory of a section-9 mechanism.

    Args:
        mech: The `Mechanism`.
        traj: Trajectory with ``t`` (N,) [s], ``q``, ``qd``, ``qdd`` (N, n_actuated) in
            ``mech.actuated`` order [rad or m, /s, /s^2] and ``gravity`` (magnitude or None:
            `description.effective_gravity`).

    Returns:
        Array (N, len(output_columns(mech))) in that column order (module docstring).

    Raises:
        WorkspaceError: a sample cannot be closed, is singular, or its forces are
            inconsistent (with its time).
        InputError: idle directions or dependent actuators (the yaml's fault).
    """
    return engine(mech, effective_gravity(mech, getattr(traj, "gravity", None))).run(traj)


def indeterminate_columns(mech):
    """Output columns that move along the null space of [S J^T] at the assembled pose."""
    e = engine(mech)
    q = e.close(e.q_init).q
    pairs = e.frame_pairs(q, np.zeros(e.m.nv))
    _, jac = e.constraints(q, pairs)
    sol = cl.solve_forces(e.selection, jac, np.zeros(e.m.nv))
    cols = output_columns(mech)
    n_loop = sum(e.rows)
    prefix = len(mech.actuated) * 2 + 1
    bad = set()
    for v in sol.null_lam.T:  # the multipliers' part alone: no motion, no gravity
        loops = e.loop_wrenches(v[:n_loop], pairs)
        wrenches = e.joint_wrenches(np.zeros(e.m.nv), loops)
        base = e.joint_wrenches(np.zeros(e.m.nv), np.zeros_like(loops))
        moved = np.concatenate([(wrenches - base).ravel(), loops.ravel(), v[n_loop:]])
        bad |= {cols[prefix + i] for i in np.flatnonzero(np.abs(moved) > 1e-8)}
    return bad
