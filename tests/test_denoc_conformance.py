"""`tripteron_rps.denoc` on robots nobody here wrote: UR5 and Panda vs Pinocchio's `rnea`.

The robots come from the installed example-robot-data wheel (its ``cmeel.prefix`` tree; nothing
is downloaded) and Pinocchio builds only their kinematic tree from the unchanged URDF text
(`buildModelFromXML`, no meshes, no geometry model). The `OpenChain` for DeNOC is read off that
model: each joint's parent, placement in the parent joint frame, axis (RX/RY/RZ by name, an
unaligned joint from its motion subspace S) and the link inertia (mass, CoM and inertia about
the CoM in the joint frame; Pinocchio has already merged the URDF's fixed joints into them).

Like with like: `rnea` has no joint limits, damping, friction or armature, and neither has
DeNOC, so nothing needs switching off; the Panda's second finger joint mimics the first in the
URDF, which Pinocchio's default model ignores (two independent prismatic joints), and so does
the chain. States are seeded and deliberately beyond the joint limits (q in [-pi, pi]).

Tolerance: 1e-9 N m (N for the fingers); the torques reach ~1e2 N m, so that is
~1e5 ulp, while an error in one frame, axis or inertia shows up at 1e-3 or more.
"""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from reference.denoc_chain import OpenChain, chain_inverse_dynamics, chain_mass_matrix

TOL = 1e-9  # [N m, N]
N_STATES = 100
ROBOTS = {
    "ur5": "ur_description/urdf/ur5_robot.urdf",
    "panda": "panda_description/urdf/panda.urdf",
}
_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def robots_dir() -> Path:
    dist = importlib.metadata.distribution("example-robot-data")
    path = Path(dist.locate_file("cmeel.prefix/share/example-robot-data/robots"))
    assert path.is_dir(), f"example-robot-data robots not found at {path}"
    return path


def chain_from_pinocchio(model):
    """The DeNOC `OpenChain` of a fixed-base Pinocchio model with 1-DoF joints."""
    parent, kind, rot, pos, axis, mass, com, inertia = ([] for _ in range(8))
    for j in range(1, model.njoints):
        jm = model.joints[j]
        name = jm.shortname()
        if name.startswith("JointModelR") and jm.nq == 1:
            kind.append("revolute")
        elif name.startswith("JointModelP") and jm.nq == 1:
            kind.append("prismatic")
        else:
            raise AssertionError(f"joint type {name} not expected in these robots")
        if name[-1] in _AXES and name[-2] in "RP":
            axis.append(_AXES[name[-1]])
        else:  # unaligned: the motion subspace S = [v; w] in the joint frame
            jd = jm.createData()
            jm.calc(jd, pin.neutral(model))
            S = np.array(jd.S).ravel()
            axis.append(S[:3] if kind[-1] == "prismatic" else S[3:])
        parent.append(model.parents[j] - 1)
        placement = model.jointPlacements[j]
        rot.append(placement.rotation)
        pos.append(placement.translation)
        inert = model.inertias[j]
        mass.append(inert.mass)
        com.append(inert.lever)
        inertia.append(inert.inertia)
    return OpenChain(parent=tuple(parent), joint=tuple(kind), placement_rot=np.array(rot),
                     placement_pos=np.array(pos), axis=np.array(axis, dtype=float),
                     mass=np.array(mass), com=np.array(com), inertia_com=np.array(inertia))


@pytest.fixture(scope="module", params=sorted(ROBOTS))
def robot(request):
    model = pin.buildModelFromXML((robots_dir() / ROBOTS[request.param]).read_text())
    assert model.nq == model.nv, request.param  # fixed base, no continuous (cos, sin) joints
    rng = np.random.default_rng(2024 + len(request.param))
    q = rng.uniform(-np.pi, np.pi, (N_STATES, model.nv))
    qd = rng.uniform(-2.0, 2.0, (N_STATES, model.nv))
    qdd = rng.uniform(-5.0, 5.0, (N_STATES, model.nv))
    return request.param, model, chain_from_pinocchio(model), q, qd, qdd


def test_denoc_inverse_dynamics_matches_rnea(robot):
    """tau = N^T (M t_dot + W M E t - w^e) of DeNOC equals rnea(q, qd, qdd) with gravity."""
    name, model, chain, q, qd, qdd = robot
    data = model.createData()
    ref = np.array([pin.rnea(model, data, *s) for s in zip(q, qd, qdd, strict=True)])
    tau, _ = chain_inverse_dynamics(chain, q, qd, qdd, gravity=np.array(model.gravity.linear))
    assert np.abs(ref).max() > 10.0, name
    err = np.abs(tau - ref).max()
    assert err <= TOL, f"{name}: max |tau_denoc - tau_rnea| = {err:.3e}"


def test_denoc_gravity_and_mass_matrix_match(robot):
    """The static part (qd = qdd = 0: computeGeneralizedGravity) and N^T M N (crba) agree too."""
    name, model, chain, q, _, _ = robot
    data = model.createData()
    zero = np.zeros_like(q)
    grav = np.array([pin.computeGeneralizedGravity(model, data, s) for s in q])
    tau_g, _ = chain_inverse_dynamics(chain, q, zero, zero, gravity=np.array(model.gravity.linear))
    assert np.abs(tau_g - grav).max() <= TOL, f"{name}: gravity torques"
    M_ref = []
    for s in q[:20]:
        M = pin.crba(model, data, s)
        M_ref.append(np.triu(M) + np.triu(M, 1).T)  # crba fills the upper triangle
    M_denoc = chain_mass_matrix(chain, q[:20])
    assert np.abs(M_denoc - np.array(M_ref)).max() <= TOL, f"{name}: mass matrix"
