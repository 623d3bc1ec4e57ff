"""An independent Pinocchio reference of closed-loop inverse dynamics at given states.

Given a sample's tree state (q, qd, qdd) by joint name, it checks the closures with
Pinocchio's own frames and builds the forces from Pinocchio alone, with none of the engine's
code (no MjSpec, no shared closure rows):

* closure frames as Pinocchio operational frames (`pin.Frame` on the URDF link's joint);
* constraint Jacobian from `getFrameJacobian` (LOCAL_WORLD_ALIGNED): the point rows
  v_B - v_A of every closure, and U^T (omega_B - omega_A) with U the moment directions the
  closure transmits (6d: all three axes; revolute: x_A, y_A, normal to the common z;
  universal: y_B x x_A); a lock is the row e_j. The multiplier is then the wrench on C_B's
  body [force; U lambda_m about C_B's origin], world axes (minus it on C_A's body);
* [S_act S_lock J^T] x = rnea(q, qd, qdd), solved by `numpy.linalg.lstsq` (minimum norm);
* joint wrenches from `rnea` with the loop wrenches as external forces (``fext`` in each
  joint's local frame): `data.f[i]` is the wrench of joint i's parent on its subtree.

Which columns are unique: a column is indeterminate when it changes along the null space of
[S J^T] (computed here, by SVD).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

WRENCH = ("fx", "fy", "fz", "mx", "my", "mz")


def _moment_axes(kind, rot_a, rot_b):
    """U (3, r): the moment directions a closure transmits (module docstring)."""
    if kind == "6d":
        return np.eye(3)
    if kind == "revolute":
        return rot_a[:, :2]
    if kind == "universal":
        return np.cross(rot_b[:, 1], rot_a[:, 0])[:, None]
    return np.zeros((3, 0))


def _moment_axes_rate(kind, rot_a, rot_b, om_a, om_b):
    """dU/dt for `_moment_axes` (axes fixed in A or B turn with omega_A, omega_B)."""
    if kind == "revolute":
        return np.cross(om_a, rot_a[:, :2].T).T
    if kind == "universal":
        x_a, y_b = rot_a[:, 0], rot_b[:, 1]
        return (np.cross(np.cross(om_b, y_b), x_a) + np.cross(y_b, np.cross(om_a, x_a)))[:, None]
    return np.zeros((3, 0 if kind == "3d" else 3))


def _angle_left(kind, rot_a, rot_b):
    """The angle a closure's rotational condition misses by [rad] (0 when it holds)."""
    if kind == "6d":
        return float(np.linalg.norm(pin.log3(rot_a.T @ rot_b)))
    if kind == "revolute":  # between z_A and z_B (a flipped z is pi)
        za, zb = rot_a[:, 2], rot_b[:, 2]
        return float(np.arctan2(np.linalg.norm(np.cross(za, zb)), za @ zb))
    if kind == "universal":
        return abs(float(np.arcsin(np.clip(rot_a[:, 0] @ rot_b[:, 1], -1.0, 1.0))))
    return 0.0


class Reference:
    """Pinocchio model of a `Mechanism` with its closure frames."""

    def __init__(self, mech):
        self.mech = mech
        self.model = model = pin.buildModelFromXML(mech.urdf_text)
        model.gravity.linear = np.asarray(mech.gravity, dtype=float)
        self.frames = []
        for c in mech.closures:
            ids = []
            for link, pose in ((c.link_a, c.placement_a), (c.link_b, c.placement_b)):
                body = model.frames[model.getFrameId(link)]
                placement = body.placement * pin.SE3(pose[:3, :3], pose[:3, 3])
                ids.append(model.addFrame(pin.Frame(f"loop{c.index}_{link}", body.parentJoint,
                                                    placement, pin.OP_FRAME)))
            self.frames.append(ids)
        self.data = model.createData()
        for j in mech.joints:
            if model.joints[model.getJointId(j.name)].nq != 1:
                raise ValueError(f"reference handles 1-coordinate joints only: {j.name}")

    def vector(self, values):
        """Pinocchio q/v/a vector from a joint name -> value mapping."""
        out = np.zeros(self.model.nv)
        for name, value in values.items():
            out[self.model.joints[self.model.getJointId(name)].idx_v] = value
        return out

    def closure_errors(self, q, v, a):
        """Max |position|, |velocity| and |acceleration| mismatch of the closure frames.

        Position: origins (and for 6d the rotation angle of R_A^T R_B [rad]); velocity and
        acceleration: the frames' classical linear (and for 6d angular) quantities.
        """
        model, data = self.model, self.data
        pin.forwardKinematics(model, data, q, v, a)
        pin.updateFramePlacements(model, data)
        lwa = pin.LOCAL_WORLD_ALIGNED
        err = np.zeros(3)
        for c, (fa, fb) in zip(self.mech.closures, self.frames, strict=True):
            pa, pb = data.oMf[fa], data.oMf[fb]
            ra, rb = pa.rotation, pb.rotation
            err[0] = max(err[0], np.abs(pb.translation - pa.translation).max(),
                         _angle_left(c.kind, ra, rb))
            va, vb = (pin.getFrameVelocity(model, data, f, lwa).vector for f in (fa, fb))
            u = _moment_axes(c.kind, ra, rb)
            dv, dw = vb[:3] - va[:3], vb[3:] - va[3:]
            err[1] = max(err[1], np.abs(dv).max(), np.abs(u.T @ dw).max(initial=0.0))
            aa, ab = (pin.getFrameClassicalAcceleration(model, data, f, lwa).vector
                      for f in (fa, fb))
            u_dot = _moment_axes_rate(c.kind, ra, rb, va[3:], vb[3:])
            ang = u.T @ (ab[3:] - aa[3:]) + u_dot.T @ dw  # d/dt (U^T (omega_B - omega_A))
            err[2] = max(err[2], np.abs(ab[:3] - aa[:3]).max(), np.abs(ang).max(initial=0.0))
        return err

    def solve(self, q, v, a):
        """Reference outputs at one state: dict column -> value, and the indeterminate set."""
        model, data, mech = self.model, self.data, self.mech
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        lwa = pin.LOCAL_WORLD_ALIGNED
        rows, blocks = [], []
        for c, (fa, fb) in zip(mech.closures, self.frames, strict=True):
            jac = (pin.getFrameJacobian(model, data, fb, lwa)
                   - pin.getFrameJacobian(model, data, fa, lwa))
            u = _moment_axes(c.kind, data.oMf[fa].rotation, data.oMf[fb].rotation)
            rows.append(np.concatenate([jac[:3], u.T @ jac[3:]]))
            blocks.append(u)
        fixed = [*mech.actuated, *mech.locked]
        sel = np.zeros((model.nv, len(fixed)))
        for k, name in enumerate(fixed):
            sel[model.joints[model.getJointId(name)].idx_v, k] = 1.0
        big_a = np.concatenate([sel, np.concatenate(rows).T], axis=1)
        b = pin.rnea(model, data, q, v, a).copy()
        x = np.linalg.lstsq(big_a, b, rcond=None)[0]
        _, s, vt = np.linalg.svd(big_a)
        rank = int(np.sum(s > 1e-10 * s[0]))
        out = self._columns(q, v, a, x, blocks)
        indeterminate = set()
        for n in vt[rank:]:
            moved = self._columns(q, v, a, x + n, blocks)
            scale = max(1.0, np.abs(b).max())
            indeterminate |= {k for k in out if abs(moved[k] - out[k]) > 1e-9 * scale}
        return out, indeterminate, np.linalg.norm(big_a @ x - b)

    def _columns(self, q, v, a, x, blocks):
        """Output columns from the multipliers x = [tau; mu; lambda]."""
        model, data, mech = self.model, self.data, self.mech
        n_act, n_fixed = len(mech.actuated), len(mech.actuated) + len(mech.locked)
        out = {f"act_{j}": x[k] for k, j in enumerate(mech.actuated)}
        out.update({f"lock_{j}": x[n_act + k] for k, j in enumerate(mech.locked)})
        fext = pin.StdVec_Force()
        for _ in range(model.njoints):
            fext.append(pin.Force.Zero())
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        start = n_fixed
        for c, (fa, fb), u in zip(mech.closures, self.frames, blocks, strict=True):
            lam = x[start:start + 3 + u.shape[1]]
            start += 3 + u.shape[1]
            wrench = np.concatenate([lam[:3], u @ lam[3:]])  # on B, about C_B's origin, world
            centre = data.oMf[fb].translation
            out.update({f"loop{c.index}_{w}": wrench[i] for i, w in enumerate(WRENCH)})
            about_origin = pin.Force(wrench[:3], wrench[3:] + np.cross(centre, wrench[:3]))
            for frame, sign in ((fb, 1.0), (fa, -1.0)):
                joint = model.frames[frame].parentJoint
                local = data.oMi[joint].actInv(pin.Force(sign * about_origin.vector))
                fext[joint] = fext[joint] + local
        pin.rnea(model, data, q, v, a, fext)
        for j in mech.joints:
            i = model.getJointId(j.name)
            world = data.oMi[i].act(data.f[i])
            origin = data.oMi[i].translation
            moment = world.angular - np.cross(origin, world.linear)
            values = np.concatenate([world.linear, moment])
            out.update({f"{j.name}_{w}": values[k] for k, w in enumerate(WRENCH)})
        return out
