"""Reference closed-loop inverse dynamics for the project's own test mechanisms, in Pinocchio.

Deliberately independent of the project's engines: the tree is built by Pinocchio from the
xacro-expanded URDF, the passive joints are solved from the closures by a plain Gauss-Newton
(least squares, so redundant rows are fine), passive rates and accelerations from the
differentiated closures, and the actuator force and the closure multipliers from
``rnea = S^T tau + J_c^T lambda`` by least squares. Closure rows (C_A on body A, C_B on body
B, world axes): position ``p_A - p_B`` (every kind); ``revolute`` adds ``z_A . x_B`` and
``z_A . y_B``; ``universal`` adds ``x_A . y_B``. A row ``a . b`` (a fixed in A, b in B) has
velocity ``n . (w_A - w_B)`` with ``n = a x b`` and drift ``n . (alpha_A - alpha_B) +
n_dot . (w_A - w_B)`` at zero joint acceleration. lambda's position part is the force on A,
its dot-row parts the moments ``lambda_k n_k`` on A. A lock (``locked_joints``) is the row
``q_j - q_j(initial_configuration)``, after the closures; its multiplier is the generalized
force of the lock on its joint.
"""

from __future__ import annotations

import pathlib
import tomllib
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import xacro
import yaml

from tripteron_rps import expr

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
DOT_ROWS = {"3d": (), "revolute": ((2, 0), (2, 1)), "universal": ((0, 1),)}  # (axis A, axis B)


@dataclass
class Motion:
    """A trajectory in the form the analytic models take (t (N,), q/qd/qdd (N, n_act))."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


def load_motion(path: pathlib.Path, names, every: int = 1) -> Motion:
    """The TOML trajectory's samples (every `every`-th); exact derivatives (tripteron_rps.expr)."""
    doc = tomllib.loads(path.read_text())
    tm = doc["time"]
    n = int(np.floor((tm["stop"] - tm["start"]) / tm["step"] + 1e-9)) + 1
    t = (tm["start"] + np.arange(n) * tm["step"])[::every]
    cols = [expr.evaluate_with_derivatives(expr.parse(doc["motion"][j]), t) for j in names]
    return Motion(t, *(np.stack([c[k] for c in cols], axis=1) for k in range(3)))


class Reference:
    """A mechanism folder's tree in Pinocchio with its closures from robot.yaml."""

    def __init__(self, folder: pathlib.Path):
        self.folder = folder
        self.spec = yaml.safe_load((folder / "robot.yaml").read_text())
        urdf = xacro.process_file(str(folder / self.spec.get("urdf", "robot.urdf"))).toxml()
        self.model = pin.buildModelFromXML(urdf)
        self.model.gravity.linear = np.array(self.spec.get("gravity", [0.0, 0.0, -9.81]))
        self.data = self.model.createData()
        m = self.model
        self.names = [m.names[i] for i in range(1, m.njoints)]
        assert all(m.joints[i].nq == 1 and m.joints[i].nv == 1 for i in range(1, m.njoints))
        self.idx = {name: m.joints[m.getJointId(name)].idx_q for name in self.names}
        self.act = [self.idx[j] for j in self.spec["name_mot"]]
        self.pas = [i for i in range(m.nq) if i not in self.act]
        self.closures = [(m.getFrameId(a), m.getFrameId(b), kind) for (a, b), kind
                         in zip(self.spec["closed_loop"], self.spec["type"], strict=True)]
        for fa, fb, _ in self.closures:
            assert fa < len(m.frames) and fb < len(m.frames), "closure frame not in the tree"
        start = self.configuration(self.spec.get("initial_configuration", {}))
        self.locks = [(self.idx[j], start[self.idx[j]]) for j in self.spec.get("locked_joints", [])]

    def configuration(self, values: dict) -> np.ndarray:
        """Tree configuration from ``{joint: value}`` (others 0)."""
        q = np.zeros(self.model.nq)
        for name, value in values.items():
            q[self.idx[name]] = value
        return q

    def _frames(self, q, v=None, a=None):
        m, d = self.model, self.data
        v = np.zeros(m.nv) if v is None else v
        pin.forwardKinematics(m, d, q, v, np.zeros(m.nv) if a is None else a)
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)

    def rows(self, q, v=None):
        """Closure residual r (n_rows,), Jacobian J_c (n_rows, nv) and drift (n_rows,)."""
        m, d = self.model, self.data
        v = np.zeros(m.nv) if v is None else v
        self._frames(q, v)
        res, jac, drift = [], [], []
        for fa, fb, kind in self.closures:
            Xa, Xb = d.oMf[fa], d.oMf[fb]
            Ja, Jb = (pin.getFrameJacobian(m, d, f, LWA) for f in (fa, fb))
            va, vb = (pin.getFrameVelocity(m, d, f, LWA) for f in (fa, fb))
            aa, ab = (pin.getFrameClassicalAcceleration(m, d, f, LWA) for f in (fa, fb))
            res.extend(Xa.translation - Xb.translation)
            jac.extend(Ja[:3] - Jb[:3])
            drift.extend(aa.linear - ab.linear)
            wa, wb = va.angular, vb.angular
            for ia, ib in DOT_ROWS[kind]:
                ea, eb = Xa.rotation[:, ia], Xb.rotation[:, ib]
                n = np.cross(ea, eb)
                n_dot = np.cross(np.cross(wa, ea), eb) + np.cross(ea, np.cross(wb, eb))
                res.append(ea @ eb)
                jac.append(n @ (Ja[3:] - Jb[3:]))
                drift.append(n @ (aa.angular - ab.angular) + n_dot @ (wa - wb))
        for j, value in self.locks:                     # lock rows q_j - value, after closures
            res.append(q[j] - value)
            jac.append(np.eye(m.nv)[j])
            drift.append(0.0)
        return np.array(res), np.array(jac), np.array(drift)

    def assemble(self, q, tol=1e-14, max_iter=30):
        """Gauss-Newton on the passive joints (actuated ones fixed) until |r| <= tol [m]."""
        q = q.copy()
        for _ in range(max_iter):
            r, J, _ = self.rows(q)
            if np.linalg.norm(r) <= tol:
                return q
            q[self.pas] -= np.linalg.lstsq(J[:, self.pas], r, rcond=None)[0]
        raise AssertionError(f"{self.folder.name}: closure not assembled, |r| = "
                             f"{np.linalg.norm(r):.3g}")

    def solve(self, motion: Motion, q0: np.ndarray):
        """Per sample: q, v, a, tau_act, closure multipliers, lock reactions, residual, J_c."""
        m, d = self.model, self.data
        out = []
        q = q0.copy()
        for k in range(motion.t.size):
            q[self.act] = motion.q[k]
            q = self.assemble(q)
            v, a = np.zeros(m.nv), np.zeros(m.nv)
            v[self.act], a[self.act] = motion.qd[k], motion.qdd[k]
            _, J, _ = self.rows(q)
            Jp = J[:, self.pas]
            v[self.pas] = -np.linalg.lstsq(Jp, J[:, self.act] @ v[self.act], rcond=None)[0]
            _, _, drift = self.rows(q, v)
            a[self.pas] = -np.linalg.lstsq(Jp, drift + J[:, self.act] @ a[self.act],
                                           rcond=None)[0]
            b = pin.rnea(m, d, q, v, a).copy()
            S = np.zeros((len(self.act), m.nv))
            S[range(len(self.act)), self.act] = 1.0
            A = np.hstack([S.T, J.T])
            x = np.linalg.lstsq(A, b, rcond=None)[0]
            n_lock = len(self.locks)
            out.append({"q": q.copy(), "v": v, "a": a, "tau": x[:len(self.act)],
                        "lam": x[len(self.act):x.size - n_lock], "lock": x[x.size - n_lock:],
                        "residual": np.linalg.norm(A @ x - b),
                        "b": np.linalg.norm(b), "J": J})
        return out

    def loop_wrench(self, q, lam, k=0):
        """Closure k's wrench of C_A's body on C_B's body (force [N], moment [N m]), world."""
        fa, fb, kind = self.closures[k]
        self._frames(q)
        start = sum(3 + len(DOT_ROWS[c[2]]) for c in self.closures[:k])
        lam = lam[start:start + 3 + len(DOT_ROWS[kind])]
        Xa, Xb = self.data.oMf[fa], self.data.oMf[fb]
        moment = sum(lam[3 + i] * np.cross(Xa.rotation[:, ia], Xb.rotation[:, ib])
                     for i, (ia, ib) in enumerate(DOT_ROWS[kind]))
        return -lam[:3], -np.asarray(moment + np.zeros(3))

    def joint_wrenches(self, q, v, a, lam):
        """Every tree joint's wrench parent -> child (force, moment about its origin), world.

        rnea with the closure forces as external forces on the bodies of C_A and C_B: data.f
        is then the wrench the parent applies to the child across each joint.
        """
        m, d = self.model, self.data
        self._frames(q)
        fext = [pin.Force.Zero() for _ in range(m.njoints)]
        for k, (fa, fb, _) in enumerate(self.closures):
            force_on_b, moment_on_b = self.loop_wrench(q, lam, k)
            for frame, sign in ((fa, -1.0), (fb, 1.0)):
                joint = m.frames[frame].parentJoint
                oMi = d.oMi[joint]
                f_w = sign * force_on_b
                m_w = sign * moment_on_b + np.cross(d.oMf[frame].translation - oMi.translation,
                                                    f_w)
                fext[joint] += pin.Force(oMi.rotation.T @ f_w, oMi.rotation.T @ m_w)
        pin.rnea(m, d, q, v, a, fext)
        out = {}
        for name in self.names:
            i = m.getJointId(name)
            R = d.oMi[i].rotation
            out[name] = (R @ d.f[i].linear, R @ d.f[i].angular)
        return out
