"""Closed-loop inverse dynamics of any section-9 mechanism with Pinocchio.

The tree is built from the URDF text (`pin.buildModelFromXML`, root link fixed to the world);
each closure frame C_A, C_B becomes an operational frame on the joint that moves its body.
`generic.MechanismModel` does the rest, batched over the samples (Newton, continuation,
rates, the [S J^T] solve); this module supplies the engine's parts (`generic`'s hooks):

* the closure frames' poses, Jacobians (LOCAL_WORLD_ALIGNED) and classical accelerations,
  filled per sample into (N, ...) arrays;
* b = M qdd + h (`rnea`, per sample; its joint forces ``data.f`` kept);
* the joint wrenches: rnea's ``data.f[i]`` (the wrench of the parent on joint i's child
  from motion and gravity, rotated to world axes, about the joint origin) minus the loop
  wrenches acting on joint i's subtree (closure k: W lambda_k on B's body at C_B's origin,
  its opposite on A's body), batched.
"""

from __future__ import annotations

import re

import numpy as np
import pinocchio as pin

from ... import closed_loop as cl
from ...errors import InputError
from ...mechanism.description import effective_gravity
from .. import generic

NEWTON_TOL = generic.NEWTON_TOL


def _urdf_revolute(text):
    """The URDF with ``continuous`` joints written as ``revolute`` (one coordinate: nq = nv)."""
    def fix(match):
        joint = match.group(0).replace('type="continuous"', 'type="revolute"')
        if "<limit" not in joint:
            joint = joint.replace("</joint>", '<limit lower="-1e30" upper="1e30" effort="0" '
                                  'velocity="0"/></joint>')
        return joint
    return re.sub(r'<joint[^>]*type="continuous".*?</joint>', fix, text, flags=re.S)


class PinocchioMechanism(generic.MechanismModel):
    """A `Mechanism` as a Pinocchio model with its closure frames.

    Attributes:
        model, data: Pinocchio model (coordinates in Pinocchio order) and its data.
        loop_frames: Per closure (frame id of C_A, frame id of C_B), named ``loop<k>_A/B``.
        (and those of `generic.MechanismModel`)
    """

    def __init__(self, mech, gravity=None):
        try:
            self.model = pin.buildModelFromXML(_urdf_revolute(mech.urdf_text))
        except (RuntimeError, ValueError) as exc:
            raise InputError(f"Pinocchio cannot read the tree: {exc}", file=mech.urdf_path) \
                from None
        m = self.model
        m.gravity.linear = np.asarray(mech.gravity if gravity is None else gravity, float)
        names = [m.names[i] for i in range(1, m.njoints)]
        if m.nq != m.nv or sorted(names) != sorted(mech.joint_names):
            raise InputError("Pinocchio's joints differ from the URDF's moving joints",
                             file=mech.urdf_path)
        super().__init__(mech, {n: m.idx_vs[m.getJointId(n)] for n in names})
        self.loop_frames = []
        for c in mech.closures:
            pair = []
            for link, placement, tag in ((c.link_a, c.placement_a, "A"),
                                         (c.link_b, c.placement_b, "B")):
                body = m.frames[m.getFrameId(link, pin.BODY)]
                pose = body.placement * pin.SE3(placement[:3, :3].copy(), placement[:3, 3])
                pair.append(m.addFrame(pin.Frame(f"loop{c.index}_{tag}", body.parentJoint,
                                                 pose, pin.FrameType.OP_FRAME)))
            self.loop_frames.append(tuple(pair))
        self.data = m.createData()
        # per closure the joints moving its A and B frames (0: the world);
        # _subtree[i - 1, c] = (joint i supports B's joint) - (joint i supports A's joint):
        # the sign closure c's wrench enters joint i's subtree
        ends = [tuple(m.frames[f].parentJoint for f in pair) for pair in self.loop_frames]
        self._subtree = np.zeros((m.njoints - 1, len(ends)))
        for k, (ja, jb) in enumerate(ends):
            for j, sign in ((jb, 1.0), (ja, -1.0)):
                for i in (i for i in m.supports[j] if i):
                    self._subtree[i - 1, k] += sign
        self._frame_ids = [a for a, _ in self.loop_frames] + [b for _, b in self.loop_frames]
        self._joint_rows = np.array([m.getJointId(j.name) - 1 for j in mech.joints], dtype=int)
        nf = len(self._frame_ids)
        self._pose, self._jac = np.zeros((nf, 4, 4)), np.zeros((nf, 6, m.nv))
        self._pos, self._rot = self._pose[:, :3, 3], self._pose[:, :3, :3]  # views
        self._zero = np.zeros(m.nv)

    # -- the hooks of generic.MechanismModel ----------------------------------------------
    def frames(self, q):
        """Closure frames at q: origins (2k, 3) [m], axes (2k, 3, 3), Jacobians (2k, 6, n).

        Jacobians LOCAL_WORLD_ALIGNED: [v; omega] of the frame origin, world axes; the arrays
        are reused buffers.
        """
        m, d = self.model, self.data
        pin.computeJointJacobians(m, d, q)  # (also the joint placements)
        pin.updateFramePlacements(m, d)
        oMf, lwa = d.oMf, pin.LOCAL_WORLD_ALIGNED
        for i, fid in enumerate(self._frame_ids):
            self._pose[i] = oMf[fid].homogeneous
            self._jac[i] = pin.getFrameJacobian(m, d, fid, lwa)
        return self._pos, self._rot, self._jac

    def dynamics_pass(self, q, qd):
        """The frames' classical accelerations at qdd = 0 (N, 2k, 6) (`forwardKinematics`).

        ctx keeps the joint placements (N, n_joints, 4, 4) for `wrench_pass`.
        """
        m, d, lwa = self.model, self.data, pin.LOCAL_WORLD_ALIGNED
        acc = np.empty((len(q), len(self._frame_ids), 6))
        pose = np.empty((len(q), m.njoints - 1, 4, 4))
        for i in range(len(q)):  # (tolist: one call per element instead of two)
            pin.forwardKinematics(m, d, q[i], qd[i], self._zero)
            pose[i] = [p.homogeneous for p in d.oMi.tolist()[1:]]
            for r, fid in enumerate(self._frame_ids):
                acc[i, r] = pin.getFrameClassicalAcceleration(m, d, fid, lwa).vector
        return acc, {"q": q, "qd": qd, "rot": pose[..., :3, :3], "org": pose[..., :3, 3]}

    def tree_forces(self, ctx, qdd):
        """The generalized forces M qdd + h by `rnea` (gravity included), (N, n).

        ctx keeps rnea's joint forces ``data.f`` (local axes, about each joint origin) for
        `wrench_pass`.
        """
        m, d = self.model, self.data
        q, qd = ctx["q"], ctx["qd"]
        b = np.empty((len(q), m.nv))
        force = np.empty((len(q), m.njoints - 1, 6))
        for i in range(len(q)):
            b[i] = pin.rnea(m, d, q[i], qd[i], qdd[i])
            force[i] = [f.vector for f in d.f.tolist()[1:]]
        ctx.update(qdd=qdd, force=force)
        return b

    def wrench_pass(self, ctx, qdd, loops, pos):
        """Parent-on-child wrench of every joint, world axes, at its origin, (N, n_joints, 6).

        Rows in ``mech.joints`` order.

        The joint wrench is linear in the external forces, so it is rnea's ``data.f[i]``
        (motion and gravity, rotated to world axes) minus the loop wrenches acting on joint
        i's subtree (moved to its origin); the rnea of `tree_forces` is reused.
        """
        if ctx.get("qdd") is None or not np.array_equal(ctx["qdd"], qdd):
            self.tree_forces(ctx, qdd)
        rot, org = ctx["rot"], ctx["org"]
        force = ctx["force"].reshape(rot.shape[:2] + (2, 3))
        out = np.einsum("njab,njkb->njka", rot, force).reshape(rot.shape[:2] + (6,))
        if self.k:
            world = loops.copy()  # moments about the world origin
            world[..., 3:] += cl.cross(pos[:, self.k:], loops[..., :3])
            sub = np.einsum("jc,ncx->njx", self._subtree, world)  # per joint's subtree
            out[..., :3] -= sub[..., :3]
            out[..., 3:] -= sub[..., 3:] - cl.cross(org, sub[..., :3])
        return out[:, self._joint_rows]


def solve_states(mech, traj, fast=True, start=None):
    """The output table and the tree states: (table (N, n_cols), q, qd, qdd (N, n)).

    q, qd, qdd are in Pinocchio coordinate order (`PinocchioMechanism.idx`); `fast`: see
    `generic.solve_states`; `start`: a closed q to continue from (`generic.closure_pass`).
    """
    return generic.solve_states(PinocchioMechanism(mech, effective_gravity(mech, traj.gravity)),
                                traj, fast=fast, start=start)


def solve(mech, traj):
    """Section-9 output table of one trajectory, shape (N, len(output_columns(mech)))."""
    return solve_states(mech, traj)[0]


def indeterminate_columns(mech):
    """Output columns that move along the null space of [S J^T] at the assembled pose."""
    return generic.indeterminate_columns(PinocchioMechanism(mech))
