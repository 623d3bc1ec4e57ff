"""Closed-loop inverse dynamics of any section-9 mechanism with Pinocchio.

The tree is built from the URDF text (`pin.buildModelFromXML`, root link fixed to the world);
each closure frame C_A, C_B becomes an operational frame on the joint that moves its body.
`generic.MechanismModel` does the rest (Newton, continuation, rates, the [S J^T] solve); this
module supplies the engine's three parts:

* the closure frames' poses, Jacobians (LOCAL_WORLD_ALIGNED) and classical accelerations;
* b = M qdd + h (`rnea`);
* the joint wrenches: the multipliers applied as external wrenches (closure k: W lambda_k on
  B's body at C_B's origin, its opposite on A's body) in a second `rnea`, whose `data.f[i]`
  is the wrench of the parent on joint i's child (rotated to world axes, joint origin).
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
        frames: Per closure (frame id of C_A, frame id of C_B), named ``loop<k>_A/B``.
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
        self.data = m.createData()
        # per closure the joints moving its A and B frames (0: the world); the velocity index
        # of each joint 1..njoints-1; _subtree[i - 1, k] = (joint i supports B's joint) -
        # (joint i supports A's joint): the sign closure k's wrench enters joint i's subtree
        ends = [tuple(m.frames[f].parentJoint for f in pair) for pair in self.frames]
        self._vs = np.array([m.idx_vs[i] for i in range(1, m.njoints)], dtype=int)
        self._subtree = np.zeros((m.njoints - 1, len(ends)))
        for k, (ja, jb) in enumerate(ends):
            for j, sign in ((jb, 1.0), (ja, -1.0)):
                for i in (i for i in m.supports[j] if i):
                    self._subtree[i - 1, k] += sign
        self._frame_ids = [f for pair in self.frames for f in pair]
        self._zero = np.zeros(m.nv)
        self._rnea_at = None  # (q, qd, qdd) of the last rnea (what data.f holds)
        self._frames_at = None  # (q, frames) of the last frame_pairs

    # -- kinematics ------------------------------------------------------------------------
    def frame_pairs(self, q, qd=None):
        """(Frame A, Frame B) per closure at q (with classical accelerations at qdd = 0).

        Poses and Jacobians at the q of the previous call are reused (Newton's last
        evaluation is the drift's configuration): then only the accelerations are computed.
        """
        m, d = self.model, self.data
        lwa = pin.LOCAL_WORLD_ALIGNED
        if qd is not None:  # velocities and classical accelerations at qdd = 0
            pin.forwardKinematics(m, d, q, qd, self._zero)
        last = self._frames_at
        if last is not None and np.array_equal(last[0], q):
            frames = last[1]
        else:
            pin.computeJointJacobians(m, d, q)  # (also the placements)
            pin.updateFramePlacements(m, d)
            oMf, frames = d.oMf, []
            for fid in self._frame_ids:
                pose = oMf[fid].homogeneous
                frames.append(cl.Frame(pose[:3, :3], pose[:3, 3],
                                       pin.getFrameJacobian(m, d, fid, lwa)))
            self._frames_at = (q.copy(), frames)
        if qd is not None:
            frames = [f._replace(acc=pin.getFrameClassicalAcceleration(m, d, fid, lwa).vector)
                      for f, fid in zip(frames, self._frame_ids, strict=True)]
        return list(zip(frames[::2], frames[1::2], strict=True))

    # -- dynamics ---------------------------------------------------------------------------
    def inverse_dynamics(self, q, qd, qdd):
        """The generalized forces M qdd + h (rnea, gravity included), shape (n,)."""
        tau = pin.rnea(self.model, self.data, q, qd, qdd).copy()
        self._rnea_at = np.concatenate([q, qd, qdd])  # what data.f now holds
        return tau

    def joint_wrenches(self, q, qd, qdd, lam, pairs, with_motion=True):
        """Parent-on-child wrench of every joint (Pinocchio order), world axes, (n, 6).

        `lam`: multipliers of the closure rows; closure k's wrench W lambda_k acts on B's body
        at C_B's origin and its opposite on A's body. The joint wrench is linear in the
        external forces, so it is rnea's `data.f[i]` (motion and gravity, rotated to world
        axes) minus the loop wrenches acting on joint i's subtree (moved to its origin); the
        rnea of `inverse_dynamics` at the same state is reused.
        """
        m, d = self.model, self.data
        if with_motion:
            if self._rnea_at is None or \
                    not np.array_equal(self._rnea_at, np.concatenate([q, qd, qdd])):
                self.inverse_dynamics(q, qd, qdd)
        else:  # placements only: the multipliers' part alone
            pin.forwardKinematics(m, d, q)
            self._rnea_at = None
        oMi, f = d.oMi, d.f
        pose = np.array([oMi[i].homogeneous for i in range(1, m.njoints)])
        out = np.zeros((m.njoints - 1, 6))
        if with_motion:
            force = np.array([f[i].vector for i in range(1, m.njoints)]).reshape(-1, 2, 3)
            out[:] = np.einsum("nij,nkj->nki", pose[:, :3, :3], force).reshape(-1, 6)
        if pairs:
            loops = self.loop_wrenches(lam, pairs)
            loops[:, 3:] += cl.cross(np.array([fb.pos for _, fb in pairs]), loops[:, :3])
            sub = np.dot(self._subtree, loops)  # world origin, per joint's subtree
            out[:, :3] -= sub[:, :3]
            out[:, 3:] -= sub[:, 3:] - cl.cross(pose[:, :3, 3], sub[:, :3])
        result = np.empty_like(out)
        result[self._vs] = out
        return result


def solve_states(mech, traj, fast=True):
    """The output table and the tree states: (table (N, n_cols), q, qd, qdd (N, n)).

    q, qd, qdd are in Pinocchio coordinate order (`PinocchioMechanism.idx`); `fast`: see
    `generic.solve_states`.
    """
    return generic.solve_states(PinocchioMechanism(mech, effective_gravity(mech, traj.gravity)),
                                traj, fast=fast)


def solve(mech, traj):
    """Section-9 output table of one trajectory, shape (N, len(output_columns(mech)))."""
    return solve_states(mech, traj)[0]


def indeterminate_columns(mech):
    """Output columns that move along the null space of [S J^T] at the assembled pose."""
    return generic.indeterminate_columns(PinocchioMechanism(mech))
