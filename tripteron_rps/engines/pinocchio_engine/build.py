"""Pinocchio engine state of one mechanism: model, data, closure frames, views into data.

`engine(params, variant)` builds it once per parameter set (xacro, URDF parsing, frames) and
caches it. Pinocchio 4.1 facts used: ``data.oMi[j].translation``, ``data.oMi[j].rotation``,
``data.J``, ``data.v[j].vector``, ``data.a[j].vector``, ``data.f[j].vector`` and an external
force's ``.vector`` are numpy views into the C++ objects, valid as long as ``data`` lives, so a
per-sample gather is one numpy call over a list of views instead of a Python object per frame;
``data.J`` after `computeJointJacobians` is the world Jacobian of every joint (masked by a
frame's support and shifted to the frame's origin it equals `getFrameJacobian`,
LOCAL_WORLD_ALIGNED, bit for bit: `Engine.frame_jacobians`).
"""

from __future__ import annotations

import pickle

import numpy as np
import pinocchio as pin

from tripteron_rps.engines import closed_loop as cl
from tripteron_rps.engines.pinocchio_engine import system

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class Engine:
    """Preallocated Pinocchio state of one mechanism (model, data, frame ids, views).

    Built once per parameter set and variant (`engine`). The per-sample loops read Pinocchio's
    results through numpy views into ``data`` made here (``data.oMi[j].rotation``,
    ``data.v[j].vector``, ``data.f[j].vector``, ``data.J``, ...: each one is a view, valid as
    long as ``data``), which costs one numpy call per gathered list instead of a Python object
    per frame.
    """

    def __init__(self, system, params, variant):
        self.sys, self.model = system, system.model
        self.data = d = self.model.createData()
        m, ids = self.model, system.joint_ids
        self.nv, self.k = m.nv, len(system.closures)
        self.selection = np.zeros((self.nv, 3))
        self.selection[system.actuated, [0, 1, 2]] = 1.0
        v_to_q = {m.idx_vs[j]: m.idx_qs[j] for j in range(1, m.njoints) if m.nvs[j] == 1}
        self.act_q = np.array([v_to_q[i] for i in system.actuated])
        self.fext = pin.StdVec_Force()
        for _ in range(m.njoints):
            self.fext.append(pin.Force.Zero())
        # Closure frames: parent joint and constant placement in it (rotation, translation).
        self.frame_ids = list(system.frames_a) + list(system.frames_b)
        self.frame_joint = [m.frames[f].parentJoint for f in self.frame_ids]
        self.frame_in_joint = [(m.frames[f].placement.rotation.copy(),
                                m.frames[f].placement.translation.copy()) for f in self.frame_ids]
        if params.mechanism == "tripteron":
            x = "le_x_2" if variant == "modified" else "le_x"
            names = [f"{j}_{n}" for j in ("pu", "ul") for n in "xyz"] + [x]
        else:
            names = [f"{j}_{k}" for j in ("rl", "pu") for k in (1, 2, 3)]
        self.out_joints = [ids[n] for n in names]
        self.closure_set = cl.ClosureSet(system.closures)
        self.angular = bool(self.closure_set.pairs)
        self.zeros = np.zeros(self.nv)
        self.pos = self.rot = self.jac = None
        self.integrate = None if m.nq == m.nv else (lambda q, dv: pin.integrate(m, q, dv))
        # Joint placements kept per sample: the closure frames' joints first, the output
        # joints, the end-effector frame's joint; frames and end effector follow from them.
        ee = m.frames[system.ee_frame]
        self.ee_in_joint = (ee.placement.rotation.copy(), ee.placement.translation.copy())
        self.frame_joints = list(dict.fromkeys(self.frame_joint))  # unique, in order
        self.joints = list(dict.fromkeys(self.frame_joints + self.out_joints + [ee.parentJoint]))
        self.frame_slot = np.array([self.frame_joints.index(j) for j in self.frame_joint])
        self.out_pose = np.array([self.joints.index(j) for j in self.out_joints])
        self.ee_slot = self.joints.index(ee.parentJoint)
        self.trans_views = [d.oMi[j].translation for j in self.joints]
        self.rot_views = [d.oMi[j].rotation for j in self.joints]
        n_fj = len(self.frame_joints)
        self.frame_trans_views, self.frame_rot_views_j = (self.trans_views[:n_fj],
                                                          self.rot_views[:n_fj])
        self.pos_views = [d.oMf[f].translation for f in self.frame_ids]
        self.frame_rot_views = [d.oMf[f].rotation for f in self.frame_ids]
        self.world_jac = d.J  # (6, nv) view, filled by computeJointJacobians
        self.v_views = [d.v[j].vector for j in self.frame_joints]
        self.a_views = [d.a[j].vector for j in self.frame_joints]
        self.fext_views = [self.fext[j].vector for j in self.frame_joints]
        self.f_views = [d.f[j].vector for j in self.out_joints]
        # support of each closure frame's joint: the velocity columns of its frame Jacobian
        self.frame_mask = np.zeros((len(self.frame_ids), self.nv))
        for n, j in enumerate(self.frame_joint):
            for s in m.supports[j]:
                if s > 0:
                    self.frame_mask[n, m.idx_vs[s]:m.idx_vs[s] + m.nvs[s]] = 1.0
        # Closure frames in the subtree of each output joint, signed: +1 on B, -1 on A
        # (`external_forces`), for the linear dependence of data.f on the external forces.
        sign = np.r_[-np.ones(self.k), np.ones(self.k)]
        self.subtree_sign = np.array([[sign[n] if self.frame_joint[n] in m.subtrees[j] else 0.0
                                       for n in range(len(self.frame_ids))]
                                      for j in self.out_joints])

    def evaluate(self, q):
        """Closure residual (m,) and Jacobian (m, nv) at q.

        Keeps the closure frames: ``self.pos`` (2k, 3), ``self.rot`` (2k, 3, 3) (None when
        every closure is a point), ``self.jac`` (2k, 6, nv), C_A frames first.
        """
        m, d = self.model, self.data
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        self.pos = np.array(self.pos_views)  # copies: the views change with the next q
        self.rot = np.array(self.frame_rot_views) if self.angular else None
        self.jac = np.array([pin.getFrameJacobian(m, d, f, LWA) for f in self.frame_ids])
        return self.closure_set.stacked_rows(self.pos, self.rot, self.jac)

    def residual(self, q):
        """Closure residual (m,) at q (forward kinematics only, no Jacobian)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        rot = np.array(self.frame_rot_views) if self.angular else None
        return self.closure_set.stacked_residual(np.array(self.pos_views), rot)

    def frame_poses(self, joint_rot, joint_pos):
        """World poses of the closure frames from their joints' (oMf = oMi jMf), batched.

        Args:
            joint_rot, joint_pos: Axes and origins of `frame_joints` (or of `joints`, which
                start with them) in world, shapes (N, J, 3, 3), (N, J, 3) [m].

        Returns:
            (rot (N, 2k, 3, 3), pos (N, 2k, 3) [m]), C_A frames first.
        """
        r_j, p_j = joint_rot[:, self.frame_slot], joint_pos[:, self.frame_slot]
        r_jf = np.array([r for r, _ in self.frame_in_joint])
        t_jf = np.array([t for _, t in self.frame_in_joint])
        return r_j @ r_jf, p_j + np.einsum("nfij,fj->nfi", r_j, t_jf)

    def frame_jacobians(self, world_jac, frame_pos):
        """Closure frames' Jacobians (LOCAL_WORLD_ALIGNED) from ``data.J``, batched.

        J_f = [J_lin - p_f x J_ang; J_ang] on the support of the frame's joint (as
        `getFrameJacobian`), shapes: world_jac (N, 6, nv), frame_pos (N, 2k, 3) -> (N, 2k, 6, nv).
        """
        n, n_f = frame_pos.shape[:2]
        lin, ang = world_jac[:, None, :3], world_jac[:, None, 3:]  # (N, 1, 3, nv)
        px, py, pz = (frame_pos[..., i, None] for i in range(3))  # (N, 2k, 1)
        ax, ay, az = ang[:, :, 0], ang[:, :, 1], ang[:, :, 2]  # (N, 1, nv)
        out = np.empty((n, n_f, 6, world_jac.shape[2]))  # components by hand: 4x np.cross
        out[:, :, 0] = lin[:, :, 0] - (py * az - pz * ay)
        out[:, :, 1] = lin[:, :, 1] - (pz * ax - px * az)
        out[:, :, 2] = lin[:, :, 2] - (px * ay - py * ax)
        out[:, :, 3:] = ang
        out *= self.frame_mask[None, :, None, :]
        return out

    def ee_pose(self, joint_rot, joint_pos):
        """End-effector frame (rot (N, 3, 3), pos (N, 3) [m]) from its joint's placement."""
        r_j, p_j = joint_rot[:, self.ee_slot], joint_pos[:, self.ee_slot]
        r_je, t_je = self.ee_in_joint
        return r_j @ r_je, p_j + r_j @ t_je

    def external_forces(self, joint_rot, wrench):
        """Closure wrenches as joint-local external forces, batched over the samples.

        Args:
            joint_rot: Axes in world of the closure frames' joints (`frame_joints`),
                shape (N, J, 3, 3).
            wrench: Wrench of A on B about the joint centre, world axes, shape (N, k, 6).

        Returns:
            shape (N, J, 6): per joint of `frame_joints`, the spatial force in the joint frame
            about its origin: +wrench on B's joint, -wrench on A's joint (`closed_loop` sign
            convention; moments about each closure frame's origin, the joint centre).
        """
        signed = np.concatenate([-wrench, wrench], axis=1)  # on A, then on B
        out = np.zeros((wrench.shape[0], len(self.frame_joints), 6))
        for n, slot in enumerate(self.frame_slot):
            r_joint = joint_rot[:, slot]
            f_loc = np.einsum("nji,nj->ni", r_joint, signed[:, n, :3])
            m_loc = (np.einsum("nji,nj->ni", r_joint, signed[:, n, 3:])
                     + np.cross(self.frame_in_joint[n][1], f_loc))
            out[:, slot, :3] += f_loc
            out[:, slot, 3:] += m_loc
        return out


_CACHE = {}


def engine(params, variant):
    """The cached `Engine` of a parameter set (gravity included) and variant.

    Built once (xacro, URDF parsing, frames): the key is the exact parameters (pickle, not
    repr, which would round the floats).
    """
    key = pickle.dumps((variant, params))
    if key not in _CACHE:
        if len(_CACHE) > 8:
            _CACHE.clear()
        _CACHE[key] = Engine(system.pinocchio_system(params, variant), params, variant)
    return _CACHE[key]
