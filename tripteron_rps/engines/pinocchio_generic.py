"""Closed-loop inverse dynamics of any section-9 mechanism with Pinocchio.

The tree is built from the URDF text (`pin.buildModelFromXML`, root link fixed to the world);
each closure frame C_A, C_B becomes an operational frame on the joint that moves its body. Per
sample (the shared core, `tripteron_rps.closed_loop`, does every solve):

1. the passive coordinates close the loops and hold the locks (`closed_loop.newton`, warm
   started from the previous sample; the first from `initial_configuration`);
2. qd, qdd from J qd = 0 and J qdd + drift = 0 (`closed_loop.rates`; drift from the frames'
   classical accelerations at qdd = 0);
3. b = M qdd + h (`rnea`), then [S J^T][tau; lambda] = b (`closed_loop.solve_forces`);
4. the multipliers applied as external wrenches (closure k: W lambda_k on B's body at C_B's
   origin, its opposite on A's body) in a second `rnea`: `data.f[i]` is then the wrench of
   the parent on joint i's child, which gives the joint columns (world axes, joint origin).
"""

from __future__ import annotations

import re

import numpy as np
import pinocchio as pin

from .. import closed_loop as cl
from ..errors import InputError, WorkspaceError
from ..mechanism import structure
from ..mechanism.description import effective_gravity, output_columns

#: Newton tolerance on every closure and lock row [m or rad].
NEWTON_TOL = 1e-12


def _urdf_revolute(text):
    """The URDF with ``continuous`` joints written as ``revolute`` (one coordinate: nq = nv)."""
    def fix(match):
        joint = match.group(0).replace('type="continuous"', 'type="revolute"')
        if "<limit" not in joint:
            joint = joint.replace("</joint>", '<limit lower="-1e30" upper="1e30" effort="0" '
                                  'velocity="0"/></joint>')
        return joint
    return re.sub(r'<joint[^>]*type="continuous".*?</joint>', fix, text, flags=re.S)


class PinocchioMechanism:
    """A `Mechanism` as a Pinocchio model, its closure frames and its constraint rows.

    Attributes:
        mech: The description.
        model, data: Pinocchio model (coordinates in Pinocchio order) and its data.
        names: Joint names in Pinocchio coordinate order.
        act, free, locked: Coordinate indices of the actuated joints (name_mot order), of
            the others (passive and locked), of the locked joints (locked_joints order).
        selection: S, (n, n_act).
        q_lock: Locked values [rad or m] (from initial_configuration).
    """

    def __init__(self, mech, gravity=None):
        self.mech = mech
        try:
            self.model = pin.buildModelFromXML(_urdf_revolute(mech.urdf_text))
        except (RuntimeError, ValueError) as exc:
            raise InputError(f"Pinocchio cannot read the tree: {exc}", file=mech.urdf_path) \
                from None
        m = self.model
        m.gravity.linear = np.asarray(mech.gravity if gravity is None else gravity, float)
        self.names = [m.names[i] for i in range(1, m.njoints)]
        if m.nq != m.nv or sorted(self.names) != sorted(mech.joint_names):
            raise InputError("Pinocchio's joints differ from the URDF's moving joints",
                             file=mech.urdf_path)
        idx = {n: m.idx_vs[m.getJointId(n)] for n in self.names}
        self.idx = idx
        self.coord_names = sorted(idx, key=idx.get)
        self.prismatic = np.array([idx[j.name] for j in mech.joints if j.type == "prismatic"],
                                  dtype=int)
        self.act = np.array([idx[j] for j in mech.actuated], dtype=int)
        self.locked = np.array([idx[j] for j in mech.locked], dtype=int)
        self.free = np.array([i for i in range(m.nv) if i not in set(self.act)], dtype=int)
        self.selection = np.zeros((m.nv, len(self.act)))
        self.selection[self.act, np.arange(len(self.act))] = 1.0
        self.q_init = np.zeros(m.nq)
        for j, v in mech.initial_configuration.items():
            self.q_init[idx[j]] = v
        self.q_lock = self.q_init[self.locked].copy()
        self.frames = []
        for c in mech.closures:
            pair = []
            for link, placement, tag in ((c.link_a, c.placement_a, "A"),
                                         (c.link_b, c.placement_b, "B")):
                body = m.frames[m.getFrameId(link, pin.BODY)]
                pose = body.placement * pin.SE3(placement[:3, :3].copy(), placement[:3, 3])
                pair.append(m.addFrame(pin.Frame(f"loop{c.index}_{tag}", body.parentJoint,
                                                 pose, pin.FrameType.OP_FRAME)))
            self.frames.append(tuple(pair))
        self.rows = [cl.ROWS[c.kind] for c in mech.closures]
        self.data = m.createData()

    # -- kinematics ------------------------------------------------------------------------
    def _frame(self, fid, acc=False):
        d, m = self.data, self.model
        pose = d.oMf[fid]
        jac = pin.getFrameJacobian(m, d, fid, pin.LOCAL_WORLD_ALIGNED)
        a = (pin.getFrameClassicalAcceleration(m, d, fid, pin.LOCAL_WORLD_ALIGNED).vector
             if acc else None)
        return cl.Frame(pose.rotation.copy(), pose.translation.copy(), jac, a)

    def frame_pairs(self, q, qd=None):
        """(Frame A, Frame B) per closure at q (with classical accelerations at qdd = 0)."""
        m, d = self.model, self.data
        if qd is None:
            pin.forwardKinematics(m, d, q)
        else:
            pin.forwardKinematics(m, d, q, qd, np.zeros(m.nv))
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        return [(self._frame(a, qd is not None), self._frame(b, qd is not None))
                for a, b in self.frames]

    def constraints(self, q, pairs=None):
        """c(q) and J (rows: closures in yaml order, then the locks)."""
        pairs = self.frame_pairs(q) if pairs is None else pairs
        cs, js = [], []
        for c, (fa, fb) in zip(self.mech.closures, pairs, strict=True):
            r, j = cl.closure_rows(c.kind, fa, fb)
            cs.append(r)
            js.append(j)
        lock_rows = np.zeros((len(self.locked), self.model.nv))
        lock_rows[np.arange(len(self.locked)), self.locked] = 1.0
        cs.append(q[self.locked] - self.q_lock)
        js.append(lock_rows)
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
    def wrench_maps(self, pairs):
        """Per closure W (6, rows): its loop wrench (A on B, world, at C_B) = W lambda_k."""
        return [cl.wrench_map(c.kind, fa, fb)
                for c, (fa, fb) in zip(self.mech.closures, pairs, strict=True)]

    def joint_wrenches(self, q, qd, qdd, lam, pairs, with_motion=True):
        """Parent-on-child wrench of every joint (Pinocchio order), world axes, (n, 6).

        `lam`: multipliers of the closure rows; closure k's wrench W lambda_k acts on B's body
        at C_B's origin and its opposite on A's body (external forces of the second rnea).
        """
        m, d = self.model, self.data
        fext = [pin.Force.Zero() for _ in range(m.njoints)]
        k = 0
        for (_, fb), w, (ia, ib) in zip(pairs, self.wrench_maps(pairs), self.frames,
                                         strict=True):
            wr = w @ lam[k:k + w.shape[1]]
            k += w.shape[1]
            world = pin.Force(wr[:3], wr[3:] + np.cross(fb.pos, wr[:3]))  # about the origin
            for fid, sign in ((ib, 1.0), (ia, -1.0)):
                j = m.frames[fid].parentJoint
                if j:
                    fext[j] = fext[j] + d.oMi[j].actInv(world * sign)
        if with_motion:
            pin.rnea(m, d, q, qd, qdd, fext)
        else:  # the multipliers' part alone: no motion, no gravity
            g = m.gravity.linear.copy()
            m.gravity.linear = np.zeros(3)
            pin.rnea(m, d, q, np.zeros(m.nv), np.zeros(m.nv), fext)
            m.gravity.linear = g
        out = np.empty((m.nv, 6))
        for i in range(1, m.njoints):
            rot = d.oMi[i].rotation
            out[m.idx_vs[i]] = np.concatenate([rot @ d.f[i].linear, rot @ d.f[i].angular])
        return out, d.tau.copy()

    def sample(self, q, qd_act, qdd_act, t=None):
        """Rates, forces and wrenches at one closed configuration q.

        Returns:
            (qd, qdd, ForceSolution, joint wrenches (n, 6) Pinocchio order, loop wrenches
            (k, 6), measure) where measure is `closed_loop.singularity_measure`.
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
            qdd = cl.rates(jac, self.act, self.free, qdd_act, bias=self.drift(q, qd, pairs))
            b = pin.rnea(self.model, self.data, q, qd, qdd).copy()
            sol = cl.solve_forces(self.selection, jac, b)
        except cl.ClosedLoopError as exc:
            raise WorkspaceError(str(exc), t=t) from None
        n_loop = sum(self.rows)
        wrenches, _ = self.joint_wrenches(q, qd, qdd, sol.lam[:n_loop], pairs)
        loops, k = [], 0
        for w in self.wrench_maps(pairs):
            loops.append(w @ sol.lam[k:k + w.shape[1]])
            k += w.shape[1]
        return qd, qdd, sol, wrenches, np.array(loops).reshape(-1, 6), measure


def _q_of(pm, q_act, q_prev=None):
    q = pm.q_init.copy() if q_prev is None else q_prev.copy()
    q[pm.act] = q_act
    return q


def solve_states(mech, traj):
    """The output table and the tree states: (table (N, n_cols), q, qd, qdd (N, n)).

    q, qd, qdd are in Pinocchio coordinate order (`PinocchioMechanism.idx`).
    """
    pm = PinocchioMechanism(mech, effective_gravity(mech, traj.gravity))
    order = [pm.idx[j.name] for j in mech.joints]
    n_loop = sum(pm.rows)
    out = np.empty((len(traj.t), len(output_columns(mech))))
    states = np.empty((3, len(traj.t), pm.model.nv))
    q = qd = qdd = None
    for i, t in enumerate(traj.t):
        if q is None:
            guess = _q_of(pm, traj.q[i])
        else:  # second-order predictor from the previous sample
            dt = t - traj.t[i - 1]
            guess = _q_of(pm, traj.q[i], q + qd * dt + 0.5 * qdd * dt * dt)
        q = pm.close(guess, t=t).q
        if i == 0:
            structure.require_determined(mech, structure.structure(pm, q))
        qd, qdd, sol, wrenches, loops, _ = pm.sample(q, traj.qd[i], traj.qdd[i], t=t)
        out[i] = np.concatenate([[t], traj.q[i], sol.tau, wrenches[order].ravel(),
                                 loops.ravel(), sol.lam[n_loop:]])
        states[:, i] = q, qd, qdd
    return out, *states


def solve(mech, traj):
    """Section-9 output table of one trajectory, shape (N, len(output_columns(mech)))."""
    return solve_states(mech, traj)[0]


def indeterminate_columns(mech):
    """Output columns that move along the null space of [S J^T] at the assembled pose."""
    pm = PinocchioMechanism(mech)
    q = pm.close(pm.q_init).q
    pairs = pm.frame_pairs(q)
    _, jac = pm.constraints(q, pairs)
    sol = cl.solve_forces(pm.selection, jac, np.zeros(pm.model.nv))
    cols = output_columns(mech)
    n_loop = sum(pm.rows)
    order = [pm.idx[j.name] for j in mech.joints]
    bad = set()
    prefix = len(mech.actuated) * 2 + 1
    for v in sol.null_lam.T:
        wrenches, _ = pm.joint_wrenches(q, None, None, v[:n_loop], pairs, with_motion=False)
        loops = np.concatenate([w @ v[k:k + w.shape[1]] for w, k in
                                zip(pm.wrench_maps(pairs), np.cumsum([0, *pm.rows[:-1]]),
                                    strict=True)]) if pm.rows else np.zeros(0)
        moved = np.concatenate([wrenches[order].ravel(), loops, v[n_loop:]])
        bad |= {cols[prefix + i] for i in np.flatnonzero(np.abs(moved) > 1e-8)}
    return bad
