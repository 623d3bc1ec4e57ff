"""Generic MuJoCo engine: closed-loop inverse dynamics of any section-9 `Mechanism`.

The model is `mujoco_build.build` (the URDF tree, massless chains merged exactly, a site per
closure frame, no equality). Every solve is the shared core's (`tripteron_rps.closed_loop`),
fed with MuJoCo's kinematics and dynamics, in MuJoCo's coordinates. The engine is a
`generic.MechanismModel` (the engine-independent half: its single-sample solve is the
reference form, tested equal), and solves a trajectory with the core's functions over a
sample axis (`tripteron_rps.closed_loop_batch`) between per-sample passes that call only
the MuJoCo stages each needs:

1. Kinematics: the actuated joints from the trajectory, the passive ones by Newton on the
   core's closure rows (`closed_loop_batch.closure_rows`) from MuJoCo's site poses
   (``mj_kinematics``) and site Jacobians (``mj_jacSite``), plus the lock rows q_j = q_j0.
   Sample 0 by the generic half's Newton from the initial configuration (the section-9
   assembly); then blocks of `BLOCK` samples together (`closed_loop_batch.newton`), started
   from the cubic extrapolation of the last four solutions.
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
from tripteron_rps import closed_loop_batch as cb
from tripteron_rps.engines import generic
from tripteron_rps.engines.mujoco_engine import generic_build as mujoco_build
from tripteron_rps.errors import WorkspaceError
from tripteron_rps.mechanism import structure
from tripteron_rps.mechanism.description import effective_gravity

#: Newton tolerance on every closure and lock row [m or rad] (the Pinocchio engine's), and
#: the target Newton aims at first (a few ulp of metre-sized coordinates: from the
#: extrapolated start one step gets near 1e-12, a second one to round-off, which keeps the
#: forces of centimetre-sized models at relative round-off too).
NEWTON_TOL, NEWTON_TARGET = 1e-12, 1e-14
#: Samples solved together by the batched Newton (extrapolated up to BLOCK steps ahead).
BLOCK = 16


def _shift(force, moment, src, dst):
    """Moment about `dst` of a wrench given about `src`: m + (src - dst) x f, (..., 3)."""
    return moment + cb.cross(src - dst, force)


class Engine(generic.MechanismModel):
    """A compiled mechanism: `generic.MechanismModel` in MuJoCo's dof order, plus batched passes.

    The single-sample interface of the generic half (``frame_pairs``, ``inverse_dynamics``,
    ``joint_wrenches``; used by its Newton at the first sample, `structure`,
    `generic.indeterminate_columns` and `generic.solve_states`) is built on the same MuJoCo
    passes as `run`, the batched trajectory solve.

    Attributes (besides `generic.MechanismModel`'s):
        mm: The `mujoco_build.MjMechanism`; m, d: its MuJoCo model and data.
    """

    def __init__(self, mech, gravity):
        self.mm = mm = mujoco_build.build(mech, gravity)
        super().__init__(mech, {name: i for i, name in enumerate(mm.coord_names)})
        self.m = m = mm.model
        self.d = mujoco.MjData(m)
        self.kinds = [c.kind for c in mech.closures]
        self.k = len(self.kinds)
        self.n_loop = sum(self.rows)
        self._jac = np.zeros((2 * self.k, 6, m.nv))
        self._jdot = np.zeros((2 * self.k, 6, m.nv))
        self._jac_views = [(self._jac[i, :3], self._jac[i, 3:], int(s))
                           for i, s in enumerate(mm.sites)]  # per site: jacp, jacr, id
        self._jdot_views = [(self._jdot[i, :3], self._jdot[i, 3:], int(s), int(b))
                            for i, (s, b) in enumerate(zip(mm.sites, mm.site_body,
                                                           strict=True))]
        self._lock_rows = np.zeros((self.locked.size, m.nv))
        self._lock_rows[np.arange(self.locked.size), self.locked] = 1.0
        self.root = m.body_rootid[mm.child_body]
        self._order = np.array([self.idx[j.name] for j in mech.joints], dtype=int)

    # -- the generic half's single-sample interface ----------------------------------------
    def frame_pairs(self, q, qd=None):
        """(Frame A, Frame B) per closure at q (classical accelerations at qdd = 0 if qd)."""
        pos, rot, jac = (x.copy() for x in self.frames(q))
        acc = self.site_accelerations(qd) if qd is not None else [None] * (2 * self.k)
        frames = [cl.Frame(rot[i], pos[i], jac[i], acc[i]) for i in range(2 * self.k)]
        return list(zip(frames[:self.k], frames[self.k:], strict=True))

    def site_accelerations(self, qd):
        """Jdot qd at the sites (2k, 6) for the positions in `self.d` (``mj_jacDot``)."""
        m, d, jdot = self.m, self.d, self._jdot
        d.qvel[:] = qd
        mujoco.mj_comVel(m, d)
        for jacp, jacr, s, b in self._jdot_views:
            mujoco.mj_jacDot(m, d, jacp, jacr, d.site_xpos[s], b)
        return np.dot(jdot, qd)

    def inverse_dynamics(self, q, qd, qdd):
        """The tree inverse dynamics b = M qdd + h by ``mj_rne`` [N, N m], shape (nv,).

        Gravity is included (the model's ``opt.gravity``).
        """
        m, d = self.m, self.d
        d.qpos[:], d.qvel[:], d.qacc[:] = q, qd, qdd
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        out = np.zeros(m.nv)
        mujoco.mj_rne(m, d, 1, out)
        return out

    def joint_wrenches(self, q, qd, qdd, lam, pairs, with_motion=True):
        """Parent-on-child wrench of every joint (dof order), world axes, at its origin, (n, 6).

        `wrench_pass` on one sample; ``with_motion=False``: the multipliers' part alone (the
        pass at rest with and without the loop wrenches, subtracted: gravity cancels).
        """
        zero = np.zeros((1, self.m.nv))
        loops = self.loop_wrenches(lam, pairs)[None]
        pos = np.array([fa.pos for fa, _ in pairs] + [fb.pos for _, fb in pairs])[None]
        self.frames(q)
        xipos = self.d.xipos[self.mm.site_body][None].copy()
        if with_motion:
            rows = self.wrench_pass(q[None], qd[None], qdd[None], loops, pos, xipos)[0]
        else:
            rows = (self.wrench_pass(q[None], zero, zero, loops, pos, xipos)
                    - self.wrench_pass(q[None], zero, zero, 0 * loops, pos, xipos))[0]
        out = np.empty_like(rows)
        out[self._order] = rows
        return out

    # -- kinematics ------------------------------------------------------------------------
    def frames(self, q):
        """Site origins (2k, 3) [m], axes (2k, 3, 3), Jacobians (2k, 6, nv) at qpos q.

        C_A sites first; the arrays are views of reused buffers (copy to keep them).
        """
        m, d = self.m, self.d
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        for jacp, jacr, s in self._jac_views:
            mujoco.mj_jacSite(m, d, jacp, jacr, s)
        sites = self.mm.sites
        return d.site_xpos[sites], d.site_xmat[sites].reshape(-1, 3, 3), self._jac

    def rows_batch(self, q, pos, rot, jac, velocity_rows=False):
        """The rows c (N, m) and J (N, m, nv) of N samples' frames (closures, then the locks)."""
        k = self.k
        c, j = cb.closure_rows(self.kinds, pos[:, :k], rot[:, :k], jac[:, :k], pos[:, k:],
                               rot[:, k:], jac[:, k:], velocity_rows=velocity_rows)
        n = q.shape[0]
        c = np.concatenate([c, q[:, self.mm.locked] - self.q_lock], axis=1)
        j = np.concatenate([j, np.broadcast_to(self._lock_rows, (n,) + self._lock_rows.shape)],
                           axis=1)
        return c, j

    def frames_batch(self, q):
        """`frames` of N configurations: pos (N, 2k, 3), rot (N, 2k, 3, 3), jac (N, 2k, 6, nv)."""
        n = q.shape[0]
        pos = np.empty((n, 2 * self.k, 3))
        rot = np.empty((n, 2 * self.k, 3, 3))
        jac = np.empty((n, 2 * self.k, 6, self.m.nv))
        for i in range(n):
            pos[i], rot[i], jac[i] = self.frames(q[i])
        return pos, rot, jac

    def closure_pass(self, traj):
        """Pass 1: the closed configuration of every sample (N, nq) and its frames.

        Sample 0 by `close` (the generic half's Newton) from the initial configuration,
        polished to `NEWTON_TARGET`; then blocks of `BLOCK` samples, each started from the
        extrapolation of the last four solutions (`closed_loop_batch.extrapolate`) and
        solved together (`closed_loop_batch.newton`). A sample the block leaves above the
        tolerance is redone alone by `close` from the previous sample's solution (`close`
        names the closures if that fails too).
        """
        n = len(traj.t)
        q = np.empty((n, self.m.nq))
        guess = self.q_init.copy()
        guess[self.act] = traj.q[0]
        q0 = self.close(guess, t=float(traj.t[0])).q
        structure.require_determined(self.mech, structure.structure(self, q0))
        last = {}

        def evaluate(x):  # keeps the last iterate's frames: usually the returned one
            last["q"], last["frames"] = x.copy(), self.frames_batch(x)
            return self.rows_batch(x, *last["frames"], velocity_rows=True)

        q[:1] = cb.newton(evaluate, q0[None], self.free, tol=NEWTON_TARGET, max_iter=3)[0]
        frames = [np.empty((n,) + x.shape[1:]) for x in last["frames"]]
        for x, y in zip(frames, self.frames_batch(q[:1]), strict=True):
            x[0] = y[0]

        for start in range(1, n, BLOCK):
            block = slice(start, min(start + BLOCK, n))
            guess = cb.extrapolate(traj.t[:start], q[:start], traj.t[block])
            guess[:, self.act] = traj.q[block]
            q[block], err, _, _ = cb.newton(evaluate, guess, self.free, tol=NEWTON_TARGET,
                                            max_iter=8)
            for i in np.flatnonzero(err > NEWTON_TOL) + start:  # alone, from the previous one
                retry = q[i - 1].copy()
                retry[self.act] = traj.q[i]
                q[i] = self.close(retry, t=float(traj.t[i])).q
            same = np.all(last["q"] == q[block], axis=1)
            for x, y in zip(frames, last["frames"], strict=True):
                x[block][same] = y[same]
            for i in np.flatnonzero(~same) + start:
                for x, y in zip(frames, self.frames(q[i]), strict=True):
                    x[i] = y
        return (q, *frames)

    # -- the passes ------------------------------------------------------------------------
    def dynamics_pass(self, q, qd):
        """Pass 2: Jdot qd at the sites, M, bias h and the sites' body CoMs.

        Returns:
            (acc (N, 2k, 6), M (N, nv, nv), h (N, nv) [N, N m], xipos (N, 2k, 3) [m]).
        """
        m, d, jdot = self.m, self.d, self._jdot
        n = q.shape[0]
        acc = np.empty((n, 2 * self.k, 6))
        mass = np.zeros((n, m.nv, m.nv))
        bias = np.empty((n, m.nv))
        xipos = np.empty((n, 2 * self.k, 3))
        bodies = self.mm.site_body
        for i in range(n):
            d.qpos[:], d.qvel[:] = q[i], qd[i]
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_crb(m, d)
            mujoco.mj_comVel(m, d)
            for jacp, jacr, s, b in self._jdot_views:
                mujoco.mj_jacDot(m, d, jacp, jacr, d.site_xpos[s], b)
            acc[i] = np.dot(jdot, qd[i])
            mujoco.mj_fullM(m, d, mass[i])
            mujoco.mj_rne(m, d, 0, bias[i])  # C(q, qd) qd + g(q), qacc = 0
            xipos[i] = d.xipos[bodies]
        return acc, mass, bias, xipos

    def wrench_pass(self, q, qd, qdd, loops, site_pos, xipos):
        """Pass 3: tree joint wrenches (N, n_joints, 6), parent on child, world, at the origins.

        Each loop wrench (A on B about C_B's origin) goes to B and its opposite to A as
        ``xfrc_applied`` [force; torque about the body's CoM xipos (N, 2k, 3)];
        ``mj_rnePostConstraint`` gives ``cfrc_int`` [moment; force] about the root's subtree
        CoM, moved to the joint origins (`mujoco_build.joint_origins`' rule).
        """
        m, d, mm, k = self.m, self.d, self.mm, self.k
        n = q.shape[0]
        xfrc = np.zeros((n, m.nbody, 6))
        for c in range(k):  # B gets the wrench, A its opposite (same body: they cancel)
            f, mo, centre = loops[:, c, :3], loops[:, c, 3:], site_pos[:, k + c]
            for side, sign in ((k + c, 1.0), (c, -1.0)):
                body = mm.site_body[side]
                xfrc[:, body, :3] += sign * f
                xfrc[:, body, 3:] += sign * _shift(f, mo, centre, xipos[:, side])
        n_j = mm.child_body.size
        cfrc, com = np.empty((n, n_j, 6)), np.empty((n, n_j, 3))
        anchor, axis = np.empty((n, n_j, 3)), np.empty((n, n_j, 3))
        ids = mm.joint_ids
        for i in range(n):
            d.qpos[:], d.qvel[:] = q[i], qd[i]
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_comVel(m, d)
            d.qacc[:] = qdd[i]
            d.xfrc_applied[:] = xfrc[i]
            mujoco.mj_rnePostConstraint(m, d)
            cfrc[i], com[i] = d.cfrc_int[mm.child_body], d.subtree_com[self.root]
            anchor[i], axis[i] = d.xanchor[ids], d.xaxis[ids]
        d.xfrc_applied[:] = 0.0
        origins = anchor  # hinges: the anchor; slides: moved along the axis by q
        if mm.slide.any():
            origins[:, mm.slide] += axis[:, mm.slide] * q[:, m.jnt_qposadr[ids[mm.slide]], None]
        out = np.empty_like(cfrc)
        out[..., :3] = cfrc[..., 3:]
        out[..., 3:] = _shift(cfrc[..., 3:], cfrc[..., :3], com, origins)
        return out

    def run(self, traj, states=None):
        """The section-9 table of a trajectory, shape (N, len(output_columns)).

        Args:
            traj: The trajectory (`solve`).
            states: None, or a dict that receives the closed states ``q``, ``qd``, ``qdd``
                (N, nv) in MuJoCo's coordinates (for the forward checks).
        """
        k = self.k
        q, pos, rot, jac = self.closure_pass(traj)
        _, j_c = self.rows_batch(q, pos, rot, jac)
        try:
            measure = np.linalg.svd(j_c[:, :, self.free], compute_uv=False)
            measure = measure[:, -1] / measure[:, 0] if j_c.shape[1] >= self.free.size \
                else np.zeros(len(traj.t))
            bad = np.flatnonzero(measure < cl.SINGULAR_RTOL)
            if bad.size:
                raise cl.ClosedLoopError(f"singular pose: the passive block's s_min/s_max = "
                                         f"{measure[bad[0]]:.3g} < {cl.SINGULAR_RTOL:g}",
                                         int(bad[0]))
            qd = cb.rates(j_c, self.act, self.free, traj.qd, full_rank=True)
            acc, mass, bias, xipos = self.dynamics_pass(q, qd)
            drift = cb.closure_drift(self.kinds, rot[:, :k], jac[:, :k], acc[:, :k],
                                     rot[:, k:], jac[:, k:], acc[:, k:], qd)
            drift = np.concatenate([drift, np.zeros((len(traj.t), self.q_lock.size))], axis=1)
            qdd = cb.rates(j_c, self.act, self.free, traj.qdd, bias=drift, full_rank=True)
            b = np.einsum("nij,nj->ni", mass, qdd) + bias
            tau, lam, _, _, _ = cb.solve_forces(self.selection, j_c, b)
        except cl.ClosedLoopError as exc:
            raise WorkspaceError(exc.args[0], t=float(traj.t[exc.args[1]])) from None
        loops = cb.loop_wrenches(self.kinds, rot[:, :k], rot[:, k:], lam[:, :self.n_loop])
        wrenches = self.wrench_pass(q, qd, qdd, loops, pos, xipos)
        n = len(traj.t)
        if states is not None:
            states.update(q=q, qd=qd, qdd=qdd)
        return np.concatenate([traj.t[:, None], traj.q, tau, wrenches.reshape(n, -1),
                               loops.reshape(n, -1), lam[:, self.n_loop:]], axis=1)


_CACHE = {}


def engine(mech, gravity=None):
    """The cached `Engine` of a mechanism under a gravity (default the mechanism's).

    Keyed on the (immutable) description object itself and the gravity: another object,
    even with equal contents, gets its own engine.
    """
    g = np.asarray(mech.gravity if gravity is None else gravity, dtype=float)
    key = (id(mech), tuple(g.tolist()))
    hit = _CACHE.get(key)
    if hit is None or hit.mech is not mech:
        if len(_CACHE) > 8:
            _CACHE.clear()
        hit = _CACHE[key] = Engine(mech, g)
    return hit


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


def solve_states(mech, traj):
    """The output table and the tree states: (table (N, n_cols), q, qd, qdd (N, nv)).

    q, qd, qdd are in MuJoCo's coordinate order (`Engine.coord_names`).
    """
    states = {}
    table = engine(mech, effective_gravity(mech, getattr(traj, "gravity", None))).run(
        traj, states=states)
    return table, states["q"], states["qd"], states["qdd"]


def indeterminate_columns(mech):
    """Output columns that move along the null space of [S J^T] at the assembled pose."""
    return generic.indeterminate_columns(engine(mech))
