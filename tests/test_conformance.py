"""Engine conformance on robot descriptions nobody here wrote: UR5 and Panda.

Both robots come from the installed example-robot-data package (its ``cmeel.prefix`` tree,
located through the package's metadata; nothing is downloaded) and are loaded without their
meshes: Pinocchio builds only the kinematic tree from the unchanged URDF text
(`buildModelFromXML`, no geometry model), MuJoCo gets it through
`tripteron_rps.engines.urdf_mjcf.mjspec_from_urdf`, which drops every geom.

Physics checked, at 100 seeded random states (q beyond the joint limits on purpose, qd, qdd):
the joint-space mass matrix (`mj_fullM` vs `crba`), the bias forces C(q, qd) qd + g(q)
(`qfrc_bias` vs `nonLinearEffects`) and the inverse dynamics M qdd + C qd + g (`mj_inverse`
and `mj_rne` vs `rnea`); the world placement of every link frame (root offset, fixed joints);
every body's mass, CoM and inertia against the URDF text; gravity in both engines.

Compared like with like: MuJoCo's URDF import adds what `rnea` does not have, and the converter
switches it off: joint limits (a constraint force whenever q is out of range: at q = 0 the
Panda's joint 4, range [-3.0718, -0.0698] rad, is out of range and MuJoCo adds about 480 N m,
shown by `test_plain_mujoco_import_adds_a_joint_limit_torque`), damping and friction loss
(`<dynamics>`: passive and dry-friction forces), armature (added to M), the mimic coupling of
the Panda's fingers (a MuJoCo equality constraint; Pinocchio's default keeps them independent),
static-body fusing, inertia-from-geometry and inertia balancing (they would change or hide
bodies). Joints are matched by name, never by index. With a free root joint (Panda on a free
flyer) the coordinates differ and are converted: Pinocchio q = (p, qx, qy, qz, qw), v = (linear,
angular) velocity both in the root frame; MuJoCo qpos = (p, qw, qx, qy, qz), qvel = (world-frame
linear velocity of the root origin, root-frame angular velocity).

Tolerances: 1e-9 (N m, N, kg m^2) for dynamics, whose largest terms are ~1e2 N m,
so 1e-9 is ~1e5 times double round-off; 1e-12 (m, kg, kg m^2, rotation entries) for geometry
and inertia, which pass through at most a 3x3 eigen-decomposition.
"""

from __future__ import annotations

import importlib.metadata
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from tripteron_rps.engines.mujoco_engine.urdf_mjcf import ROOT_JOINT_NAME, mjspec_from_urdf

TOL_DYNAMICS = 1e-9  # [N m, N, kg m^2]: conformance
TOL_GEOMETRY = 1e-12  # [m, kg, kg m^2, -]: placements and inertias, round-off tier
N_STATES = 100
ROBOTS = {
    "ur5": "ur_description/urdf/ur5_robot.urdf",
    "panda": "panda_description/urdf/panda.urdf",
}


def robots_dir() -> Path:
    """The robot descriptions shipped inside the installed example-robot-data wheel."""
    dist = importlib.metadata.distribution("example-robot-data")
    path = Path(dist.locate_file("cmeel.prefix/share/example-robot-data/robots"))
    assert path.is_dir(), f"example-robot-data robots not found at {path}"
    return path


class EnginePair:
    """One URDF in both engines, with the Pinocchio <-> MuJoCo coordinate maps built by name."""

    def __init__(self, robot: str, floating: bool = False):
        self.robot = robot
        self.urdf = (robots_dir() / ROBOTS[robot]).read_text()
        if floating:
            self.pm = pin.buildModelFromXML(self.urdf, pin.JointModelFreeFlyer())
        else:
            self.pm = pin.buildModelFromXML(self.urdf)
        self.pd = self.pm.createData()
        self.m = mjspec_from_urdf(self.urdf, floating_base=floating).compile()
        self.d = mujoco.MjData(self.m)
        assert self.m.nv == self.pm.nv, robot
        mj_names = {self.m.joint(j).name for j in range(self.m.njnt)}
        pin_names = set(self.pm.names[1:])
        assert mj_names == pin_names, f"{robot}: joint names differ: {mj_names ^ pin_names}"

    def random_mujoco_state(self, rng: np.random.Generator):
        """Random (qpos, qvel, qacc) in MuJoCo coordinates; angles up to pi, beyond the limits."""
        qpos = np.empty(self.m.nq)
        for j in range(self.m.njnt):
            adr, kind = self.m.jnt_qposadr[j], self.m.jnt_type[j]
            if kind == mujoco.mjtJoint.mjJNT_FREE:
                qpos[adr : adr + 3] = rng.uniform(-1.0, 1.0, 3)  # [m]
                quat = rng.normal(size=4)
                qpos[adr + 3 : adr + 7] = quat / np.linalg.norm(quat)  # (w, x, y, z)
            elif kind == mujoco.mjtJoint.mjJNT_HINGE:
                qpos[adr] = rng.uniform(-np.pi, np.pi)  # [rad]
            else:
                assert kind == mujoco.mjtJoint.mjJNT_SLIDE, f"{self.robot}: joint type {kind}"
                qpos[adr] = rng.uniform(-0.1, 0.1)  # [m]
        qvel = rng.uniform(-2.0, 2.0, self.m.nv)  # [rad/s, m/s]
        qacc = rng.uniform(-5.0, 5.0, self.m.nv)  # [rad/s^2, m/s^2]
        return qpos, qvel, qacc

    def to_pinocchio(self, qpos, qvel):
        """Pinocchio (q, v) and the maps T (v_pin = T qvel), c (a_pin = T qacc + c).

        Returns:
            q (nq_pin,), v (nv,), T (nv, nv), c (nv,): c is the time derivative of T times qvel,
            nonzero only for a free joint: d/dt(R^T p_dot) = R^T p_ddot - omega x v_lin.
        """
        q = np.empty(self.pm.nq)
        v = np.empty(self.pm.nv)
        c = np.zeros(self.pm.nv)
        T = np.zeros((self.pm.nv, self.pm.nv))
        for j in range(self.m.njnt):
            joint = self.pm.joints[self.pm.getJointId(self.m.joint(j).name)]
            qa, va = self.m.jnt_qposadr[j], self.m.jnt_dofadr[j]
            iq, iv = joint.idx_q, joint.idx_v
            if self.m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
                w, x, y, z = qpos[qa + 3 : qa + 7]  # MuJoCo (w, x, y, z)
                q[iq : iq + 7] = [*qpos[qa : qa + 3], x, y, z, w]  # Pinocchio (x, y, z, w)
                R = pin.Quaternion(w, x, y, z).toRotationMatrix()  # root frame -> world
                T[iv : iv + 3, va : va + 3] = R.T
                T[iv + 3 : iv + 6, va + 3 : va + 6] = np.eye(3)
                v_lin, omega = R.T @ qvel[va : va + 3], qvel[va + 3 : va + 6]
                c[iv : iv + 3] = -np.cross(omega, v_lin)
            elif joint.nq == 2:  # Pinocchio's unbounded revolute: q = (cos, sin)
                q[iq : iq + 2] = np.cos(qpos[qa]), np.sin(qpos[qa])
                T[iv, va] = 1.0
            else:
                q[iq] = qpos[qa]
                T[iv, va] = 1.0
        v[:] = T @ qvel
        return q, v, T, c


@pytest.fixture(
    scope="module",
    params=[("ur5", False), ("panda", False), ("panda", True)],
    ids=["ur5", "panda", "panda-free-flyer"],
)
def pair(request):
    return EnginePair(*request.param)


def test_mass_matrix_bias_and_inverse_dynamics(pair):
    """M, C qd + g and M qdd + C qd + g agree at 100 random states to 1e-9."""
    rng = np.random.default_rng(20240604)
    m, d, pm, pd = pair.m, pair.d, pair.pm, pair.pd
    M_mj = np.zeros((m.nv, m.nv))
    rne = np.zeros(m.nv)
    worst = dict(M=0.0, bias=0.0, inverse=0.0, rne=0.0)
    for k in range(N_STATES):
        qpos, qvel, qacc = pair.random_mujoco_state(rng)
        q, v, T, c = pair.to_pinocchio(qpos, qvel)
        a = T @ qacc + c
        d.qpos[:], d.qvel[:], d.qacc[:] = qpos, qvel, qacc
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, M_mj)
        M_pin = pin.crba(pm, pd, q)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T  # crba fills the upper triangle
        nle = pin.nonLinearEffects(pm, pd, q, v)
        d.qacc[:] = qacc
        mujoco.mj_inverse(m, d)
        mujoco.mj_rne(m, d, 1, rne)
        tau = pin.rnea(pm, pd, q, v, a)
        assert np.allclose(tau, M_pin @ a + nle, rtol=0, atol=TOL_DYNAMICS), (pair.robot, k)
        # generalised forces map as qfrc_mj = T^T tau_pin (same power); the bias at qacc = 0
        # is the Pinocchio inverse dynamics at a_pin = c
        errors = dict(
            M=np.abs(M_mj - T.T @ M_pin @ T).max(),
            bias=np.abs(d.qfrc_bias - T.T @ (nle + M_pin @ c)).max(),
            inverse=np.abs(d.qfrc_inverse - T.T @ tau).max(),
            rne=np.abs(rne - T.T @ tau).max(),
        )
        for key, err in errors.items():
            worst[key] = max(worst[key], err)
            assert err <= TOL_DYNAMICS, f"{pair.robot} state {k}: {key} differs by {err:.3e}"
    print(f"{pair.robot}: worst differences over {N_STATES} states: {worst}")


def test_link_frames_coincide(pair):
    """Every link frame (root offset, fixed joints included) has the same world pose."""
    rng = np.random.default_rng(7)
    m, d, pm, pd = pair.m, pair.d, pair.pm, pair.pd
    for k in range(10):
        qpos, qvel, _ = pair.random_mujoco_state(rng)
        q, _, _, _ = pair.to_pinocchio(qpos, qvel)
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        pin.framesForwardKinematics(pm, pd, q)
        for b in range(1, m.nbody):
            name = m.body(b).name
            frame = pd.oMf[pm.getFrameId(name, pin.FrameType.BODY)]
            dp = np.abs(d.xpos[b] - frame.translation).max()
            dR = np.abs(d.xmat[b].reshape(3, 3) - frame.rotation).max()
            assert max(dp, dR) <= TOL_GEOMETRY, f"{pair.robot} state {k} link {name}: {dp}, {dR}"


def _rpy_matrix(rpy):
    """URDF rpy: fixed-axis roll x, pitch y, yaw z, R = Rz(yaw) Ry(pitch) Rx(roll)."""
    (cr, cp, cy), (sr, sp, sy) = np.cos(rpy), np.sin(rpy)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def test_bodies_keep_the_urdf_inertials(pair):
    """Each MuJoCo body's mass, CoM and inertia tensor (link frame) equal the URDF's text."""
    m = pair.m
    for link in ET.fromstring(pair.urdf).iter("link"):
        inertial, name = link.find("inertial"), link.get("name")
        if inertial is None or name == "world":
            continue
        origin = inertial.find("origin")
        xyz = np.array(
            (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split(), float
        )
        rpy = np.array(
            (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split(), float
        )
        i = inertial.find("inertia").attrib
        I_c = np.array(
            [
                [i["ixx"], i["ixy"], i["ixz"]],
                [i["ixy"], i["iyy"], i["iyz"]],
                [i["ixz"], i["iyz"], i["izz"]],
            ],
            float,
        )
        R = _rpy_matrix(rpy)
        I_link = R @ I_c @ R.T  # about the CoM, link-frame axes [kg m^2]
        body = m.body(name)
        R_i = np.zeros(9)
        mujoco.mju_quat2Mat(R_i, body.iquat)
        R_i = R_i.reshape(3, 3)
        mass = float(inertial.find("mass").get("value"))
        assert abs(body.mass[0] - mass) <= TOL_GEOMETRY, (pair.robot, name)
        if mass > 0.0:  # a massless body's CoM is arbitrary
            assert np.abs(body.ipos - xyz).max() <= TOL_GEOMETRY, (pair.robot, name)
        I_mj = R_i @ np.diag(body.inertia) @ R_i.T
        assert np.abs(I_mj - I_link).max() <= TOL_GEOMETRY, (pair.robot, name)
    moving = m.body_weldid != 0
    pin_mass = sum(inertia.mass for inertia in pair.pm.inertias[1:])
    assert abs(m.body_mass[moving].sum() - pin_mass) <= TOL_GEOMETRY, pair.robot


def test_gravity_same_vector_and_sense(pair):
    """Both default to (0, 0, -9.81) m/s^2; a tilted gravity gives the same generalised force."""
    m, d, pm, pd = pair.m, pair.d, pair.pm, pair.pd
    assert np.array_equal(m.opt.gravity, [0.0, 0.0, -9.81]), pair.robot
    assert np.array_equal(pm.gravity.linear, [0.0, 0.0, -9.81]), pair.robot
    rng = np.random.default_rng(3)
    g_tilted = np.array([1.5, -2.0, -9.0])  # [m/s^2]
    default = m.opt.gravity.copy(), pm.gravity.linear.copy()
    try:
        m.opt.gravity[:] = g_tilted
        pm.gravity.linear = g_tilted
        for k in range(10):
            qpos, _, _ = pair.random_mujoco_state(rng)
            q, _, T, _ = pair.to_pinocchio(qpos, np.zeros(m.nv))
            d.qpos[:], d.qvel[:] = qpos, 0.0
            mujoco.mj_forward(m, d)
            g_pin = pin.computeGeneralizedGravity(pm, pd, q)
            err = np.abs(d.qfrc_bias - T.T @ g_pin).max()
            assert err <= TOL_DYNAMICS, f"{pair.robot} state {k}: gravity force differs by {err}"
    finally:
        m.opt.gravity[:], pm.gravity.linear = default


def test_plain_mujoco_import_adds_a_joint_limit_torque():
    """Why the switches: MuJoCo's own import of the Panda pushes joint 4 back into its range.

    At q = 0, qd = 0, qdd = 0 the Panda's joint 4 (range [-3.0718, -0.0698] rad) is out of
    range; the plain import's `mj_inverse` then differs from `rnea` by the limit constraint
    force, about 480 N m on joint 4; the converter's model has no such force.
    """
    root = ET.fromstring((robots_dir() / ROBOTS["panda"]).read_text())
    for link in root.iter("link"):  # only the meshes removed (MuJoCo cannot read .dae)
        for tag in ("visual", "collision"):
            for element in link.findall(tag):
                link.remove(element)
    plain = mujoco.MjSpec.from_string(ET.tostring(root, encoding="unicode")).compile()
    pair = EnginePair("panda")
    tau = pin.rnea(pair.pm, pair.pd, np.zeros(9), np.zeros(9), np.zeros(9))
    for m, expect_limit in ((plain, True), (pair.m, False)):
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        d.qacc[:] = 0.0
        mujoco.mj_inverse(m, d)
        dof4 = m.joint("panda_joint4").dofadr[0]
        extra = d.qfrc_inverse[dof4] - tau[pair.pm.joints[pair.pm.getJointId("panda_joint4")].idx_v]
        limit_rows = d.efc_type[: d.nefc] == mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT
        if expect_limit:
            assert 400.0 < extra < 550.0, f"plain import: joint-4 extra torque {extra:.1f} N m"
            assert limit_rows.sum() == 1
        else:
            assert abs(extra) <= TOL_DYNAMICS and d.nefc == 0, f"converter: {extra}, {d.nefc}"


def test_converter_rejects_bad_input():
    """Text that is not a URDF is an InputError naming the problem, not a MuJoCo crash."""
    from tripteron_rps.errors import InputError

    for text, words in (("<robot", "well-formed"), ("<mujoco/>", "<robot>")):
        with pytest.raises(InputError, match=words):
            mjspec_from_urdf(text)


def test_floating_base_joint_is_named_like_pinocchio():
    """The added free joint carries Pinocchio's root-joint name, so names map one to one."""
    m = mjspec_from_urdf((robots_dir() / ROBOTS["panda"]).read_text(), floating_base=True).compile()
    assert m.joint(ROOT_JOINT_NAME).type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert (
        ROOT_JOINT_NAME
        == pin.buildModelFromXML(
            (robots_dir() / ROBOTS["panda"]).read_text(), pin.JointModelFreeFlyer()
        ).names[1]
    )
