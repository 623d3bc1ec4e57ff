"""Generic MuJoCo engine: closed-loop inverse dynamics of any section-9 `Mechanism`.

The model is `mujoco_build.build` (the URDF tree, massless chains merged exactly, a site per
closure frame, no equality). The engine is a `generic.MechanismModel`: every solve is the
batched core's (`generic.solve_states` on `tripteron_rps.closed_loop`), fed with
MuJoCo's kinematics and dynamics in MuJoCo's coordinates by per-sample passes that call only
the MuJoCo stages each needs (`generic`'s hooks):

1. Kinematics (`frames`): MuJoCo's site poses (``mj_kinematics``) and site Jacobians
   (``mj_jacSite``), from which the core builds the closure rows, Newton and the rates.
2. Dynamics (`dynamics_pass`): the sites' classical accelerations at qdd = 0 (``mj_jacDot``
   times qd, the drift's input), M (``mj_fullM``) and the bias h (``mj_rne`` at qacc = 0,
   gravity included): b = M qdd + h (`tree_forces`).
3. Joint wrenches (`wrench_pass`): each loop wrench applied to B (and its opposite to A) as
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
from tripteron_rps.engines import generic
from tripteron_rps.engines.mujoco_engine import generic_build as mujoco_build
from tripteron_rps.mechanism.description import effective_gravity

NEWTON_TOL = generic.NEWTON_TOL


def _shift(force, moment, src, dst):
    """Moment about `dst` of a wrench given about `src`: m + (src - dst) x f, (..., 3)."""
    return moment + cl.cross(src - dst, force)


class Engine(generic.MechanismModel):
    """A compiled mechanism: `generic.MechanismModel` in MuJoCo's dof order and its passes.

    Attributes (besides `generic.MechanismModel`'s):
        mm: The `mujoco_build.MjMechanism`; m, d: its MuJoCo model and data.
    """

    def __init__(self, mech, gravity):
        self.mm = mm = mujoco_build.build(mech, gravity)
        super().__init__(mech, {name: i for i, name in enumerate(mm.coord_names)})
        self.m = m = mm.model
        self.d = mujoco.MjData(m)
        self._jac = np.zeros((2 * self.k, 6, m.nv))
        self._jdot = np.zeros((2 * self.k, 6, m.nv))
        self._jac_views = [(self._jac[i, :3], self._jac[i, 3:], int(s))
                           for i, s in enumerate(mm.sites)]  # per site: jacp, jacr, id
        self._jdot_views = [(self._jdot[i, :3], self._jdot[i, 3:], int(s), int(b))
                            for i, (s, b) in enumerate(zip(mm.sites, mm.site_body,
                                                           strict=True))]
        self.root = m.body_rootid[mm.child_body]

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

    # -- the passes ------------------------------------------------------------------------
    def dynamics_pass(self, q, qd):
        """Pass 2: Jdot qd at the sites, M, bias h and the sites' body CoMs.

        Returns:
            (acc (N, 2k, 6), ctx): ctx holds q, qd, M (N, nv, nv), h (N, nv) [N, N m] and
            the sites' body CoMs xipos (N, 2k, 3) [m].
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
        return acc, {"q": q, "qd": qd, "mass": mass, "bias": bias, "xipos": xipos}

    def tree_forces(self, ctx, qdd):
        """The generalized forces M qdd + h (N, nv) [N, N m] from `dynamics_pass`' M, h."""
        return np.einsum("nij,nj->ni", ctx["mass"], qdd) + ctx["bias"]

    def wrench_pass(self, ctx, qdd, loops, site_pos):
        """Pass 3: joint wrenches (N, n_joints, 6), parent on child, world, at the origins.

        Rows in ``mech.joints`` order.

        Each loop wrench (A on B about C_B's origin) goes to B and its opposite to A as
        ``xfrc_applied`` [force; torque about the body's CoM, `dynamics_pass`' xipos];
        ``mj_rnePostConstraint`` gives ``cfrc_int`` [moment; force] about the root's subtree
        CoM, moved to the joint origins (`mujoco_build.joint_origins`' rule).
        """
        m, d, mm, k = self.m, self.d, self.mm, self.k
        q, qd, xipos = ctx["q"], ctx["qd"], ctx["xipos"]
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

    def run(self, traj, states=None, start=None):
        """The section-9 table of a trajectory, shape (N, len(output_columns)).

        Args:
            traj: The trajectory (`solve`).
            states: None, or a dict that receives the closed states ``q``, ``qd``, ``qdd``
                (N, nv) in MuJoCo's coordinates (for the forward checks).
            start: None, or a closed qpos to continue from (`generic.closure_pass`).
        """
        table, q, qd, qdd = generic.solve_states(self, traj, start=start)
        if states is not None:
            states.update(q=q, qd=qd, qdd=qdd)
        return table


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


def solve_states(mech, traj, start=None):
    """The output table and the tree states: (table (N, n_cols), q, qd, qdd (N, nv)).

    q, qd, qdd are in MuJoCo's coordinate order (`Engine.coord_names`); `start`: a closed
    qpos to continue from (`generic.closure_pass`).
    """
    states = {}
    table = engine(mech, effective_gravity(mech, getattr(traj, "gravity", None))).run(
        traj, states=states, start=start)
    return table, states["q"], states["qd"], states["qdd"]


def indeterminate_columns(mech):
    """Output columns that move along the null space of [S J^T] at the assembled pose."""
    return generic.indeterminate_columns(engine(mech))
