"""The engine models equal the parameter files: generated URDF current, tree, masses,
inertias about the stated points and axes, joint placements, Pinocchio's constraint models.

Tolerances: `EXACT` = 1e-12 for values derived from the yaml by a few floating-point
operations (parallel-axis shifts, rpy -> rotation round trips, ~1e-16 relative, on values
<= 1.2 m or kg m^2); positions come from Pinocchio's forward kinematics of an assembled
configuration (modelgen's closed forms, ~1e-16 m).
"""

from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin
import pytest

from tripteron_rps import load_params
from tripteron_rps.engines import modelgen
from tripteron_rps.engines.pinocchio_engine import inverse as engine
from tripteron_rps.engines.pinocchio_engine import system as pin_system

EXACT = 1e-12  # [m, kg, kg m^2, -]
TRIPTERON_R = np.array([0.73, 0.42, 0.18])  # [m] an EE position inside the eq. (71) box


def _assembled(params, variant="modified"):
    system = pin_system.pinocchio_system(params, variant)
    data = system.model.createData()
    if params.mechanism == "tripteron":
        q = system.q_of(modelgen.tripteron_assembly(params, TRIPTERON_R, variant))
    else:
        coords, pos, quat = modelgen.rps_home(params)
        q = system.q_of(coords, (pos, quat))
    pin.framesForwardKinematics(system.model, data, q)
    pin.computeJointJacobians(system.model, data, q)
    return system, data, q


def _body(system, data, link):
    """(mass, CoM in world, inertia about the CoM in world axes, link frame axes in world)."""
    model = system.model
    frame = model.frames[model.getFrameId(link, pin.FrameType.BODY)]
    inertia = model.inertias[frame.parentJoint]
    o_m_i = data.oMi[frame.parentJoint]
    rot = o_m_i.rotation
    return (inertia.mass, o_m_i.act(inertia.lever), rot @ inertia.inertia @ rot.T,
            data.oMf[model.getFrameId(link, pin.FrameType.BODY)].rotation)


def _about(mass, com, inertia_com, point, axes):
    """Inertia about `point` in the columns of `axes` (parallel-axis theorem)."""
    d = com - point
    full = inertia_com + mass * (d @ d * np.eye(3) - np.outer(d, d))
    return axes.T @ full @ axes


@functools.cache
def _generated():
    return modelgen.generated_files()


@pytest.mark.parametrize("name", sorted(modelgen.URDF_FILES))
def test_generated_urdf_is_current(name):
    """models/<mech>/generated/*.urdf is what modelgen makes from the yaml now (make models)."""
    committed = modelgen.generated_path(name).read_text()
    assert committed == _generated()[name], f"{name} is stale: run make models"


@pytest.mark.parametrize("name", sorted(modelgen.URDF_FILES))
def test_urdf_is_one_tree_without_loops(name):
    robot = modelgen.check_urdf(modelgen.generated_path(name).read_text())
    assert len(robot.robot.joints) == len(robot.link_map) - 1, name


def test_tripteron_inertias_and_placements():
    """Each link's mass, CoM and inertia about its CoM in (link axis, rail axis, normal) equal
    the yaml; the joints sit at R1 = b + p e, R2 = R1 + u, the EE joint at r - c."""
    params = load_params("tripteron")
    for variant in ("modified", "original"):
        system, data, q = _assembled(params, variant)
        model = system.model
        for limb in params.limbs:
            e, n = limb.axis, limb.name
            r1 = limb.b + ((TRIPTERON_R - limb.b) @ e) * e
            joint = {j: data.oMi[system.joint_ids[f"{j}_{n}"]] for j in ("rail", "pu", "ul")}
            np.testing.assert_allclose(joint["pu"].translation, r1, atol=EXACT, err_msg=n)
            r2 = joint["ul"].translation
            ee_joint = TRIPTERON_R - limb.c
            assert abs(np.linalg.norm(r2 - r1) - params.upper.length) < EXACT, n
            assert abs(np.linalg.norm(ee_joint - r2) - params.lower.length) < EXACT, n
            # joint axes in world: the rail axis for the prismatic and both revolutes
            for j in ("rail", "pu", "ul"):
                jid = system.joint_ids[f"{j}_{n}"]
                s = pin.getJointJacobian(model, data, jid, pin.ReferenceFrame.WORLD)
                col = s[:, model.idx_vs[jid]]
                axis = col[:3] if j == "rail" else col[3:]
                np.testing.assert_allclose(axis, e, atol=EXACT, err_msg=f"{j}_{n}")
            for link, (start, end), lp in (("upper", (r1, r2), params.upper),
                                           ("lower", (r2, ee_joint), params.lower)):
                mass, com, inertia, _ = _body(system, data, f"{link}_{n}")
                link_axis = (end - start) / np.linalg.norm(end - start)
                axes = np.column_stack([link_axis, e, np.cross(link_axis, e)])
                assert abs(mass - lp.mass) < EXACT, f"{link}_{n}"
                np.testing.assert_allclose(com, start + lp.com_ratio * (end - start),
                                           atol=EXACT, err_msg=f"{link}_{n}")
                np.testing.assert_allclose(axes.T @ inertia @ axes, np.diag(lp.inertia_com),
                                           atol=EXACT, err_msg=f"{link}_{n}")
            mass, com, inertia, _ = _body(system, data, f"slider_{n}")
            assert abs(mass - params.slider_mass) < EXACT
            np.testing.assert_allclose(com, r1, atol=EXACT)
            np.testing.assert_allclose(inertia, np.diag(params.slider_inertia), atol=EXACT)
        mass, com, inertia, axes = _body(system, data, "end_effector")
        assert abs(mass - params.ee_mass) < EXACT
        np.testing.assert_allclose(com, TRIPTERON_R, atol=EXACT, err_msg=variant)
        np.testing.assert_allclose(inertia, np.diag(params.ee_inertia), atol=EXACT)
        np.testing.assert_allclose(axes, np.eye(3), atol=EXACT, err_msg="EE never rotates")
        total = sum(model.inertias[j].mass for j in range(1, model.njoints))
        assert abs(total - (3 * (params.slider_mass + params.upper.mass + params.lower.mass)
                            + params.ee_mass)) < EXACT


def test_rps_inertias_about_the_stated_points():
    """Lower leg about A_k in (leg, normal, revolute axis), upper leg about its
    lower end in (revolute, normal, leg axis), platform about ball 1 (x toward the centroid, z
    normal): Pinocchio equals the yaml's raw values; joints at A_k about t_k, balls at B_k."""
    params = load_params("rps")
    system, data, _ = _assembled(params)
    model = system.model
    centroid, _ = modelgen.rps_home_platform(params)
    for k in range(3):
        a_k, t_k = params.base_points[k], params.revolute_axes[k]
        b_k = centroid + params.platform_points[k]
        x_k = (b_k - a_k) / np.linalg.norm(b_k - a_k)
        jid = system.joint_ids[f"rl_{k + 1}"]
        np.testing.assert_allclose(data.oMi[jid].translation, a_k, atol=EXACT)
        s = pin.getJointJacobian(model, data, jid, pin.ReferenceFrame.WORLD)
        np.testing.assert_allclose(s[3:, model.idx_vs[jid]], t_k, atol=EXACT)
        mass, com, inertia, _ = _body(system, data, f"lower_{k + 1}")
        assert abs(mass - params.lower.mass) < EXACT
        np.testing.assert_allclose(com, a_k + params.lower.com_distance * x_k, atol=EXACT)
        axes = np.column_stack([x_k, np.cross(t_k, x_k), t_k])
        np.testing.assert_allclose(_about(mass, com, inertia, a_k, axes),
                                   np.diag(params.lower.inertia_given), atol=EXACT)
        lower_end = b_k - params.upper.length * x_k
        mass, com, inertia, _ = _body(system, data, f"upper_{k + 1}")
        assert abs(mass - params.upper.mass) < EXACT
        np.testing.assert_allclose(com, b_k - params.upper.com_distance * x_k, atol=EXACT)
        axes = np.column_stack([t_k, np.cross(x_k, t_k), x_k])
        np.testing.assert_allclose(_about(mass, com, inertia, lower_end, axes),
                                   np.diag(params.upper.inertia_given), atol=EXACT)
        fb = data.oMf[system.frames_b[k]].translation
        np.testing.assert_allclose(fb, b_k, atol=EXACT)
        np.testing.assert_allclose(data.oMf[system.frames_a[k]].translation, b_k, atol=EXACT)
    mass, com, inertia, axes = _body(system, data, "platform")
    b_1 = centroid + params.platform_points[0]
    toward = (centroid - b_1) / np.linalg.norm(centroid - b_1)
    frame = np.column_stack([toward, np.cross(axes[:, 2], toward), axes[:, 2]])
    assert abs(mass - params.platform_mass) < EXACT
    np.testing.assert_allclose(com, centroid, atol=EXACT)
    np.testing.assert_allclose(_about(mass, com, inertia, b_1, frame),
                               np.diag(params.platform_inertia_ball1), atol=EXACT)


@pytest.mark.parametrize("variant", ["modified", "original"])
def test_constraint_models_match_the_closure_rows(variant):
    """Pinocchio's own RigidConstraintModels (CONTACT_3D) span the same constraint rows as
    `closed_loop` (after `calc`): the ball rows are exactly -J (Pinocchio: joint1 - joint2)."""
    params = load_params("tripteron")
    system, _, q = _assembled(params, variant)
    eng = engine._Engine(system, params, variant)
    _, jac = eng.evaluate(q)
    model, data = system.model, eng.data
    cms, cds = pin.StdVec_RigidConstraintModel(), pin.StdVec_RigidConstraintData()
    for cm in system.constraint_models:
        cms.append(cm)
        cds.append(cm.createData())
    pin.computeJointJacobians(model, data, q)
    for cm, cd in zip(cms, cds, strict=True):
        cm.calc(model, data, cd)
    j_pin = pin.getConstraintsJacobian(model, data, cms, cds)
    np.testing.assert_allclose(j_pin[:3], -jac[:3], atol=EXACT)
    rank = np.linalg.matrix_rank
    assert rank(jac) == rank(j_pin) == rank(np.vstack([jac, j_pin])), variant


def test_parameters_changed_in_code_are_refused():
    """The xacro reads the yaml file itself, so parameters edited in code (not in a file) must
    not silently fall back to the file's values; gravity is not in the model and may differ."""
    import dataclasses

    import tripteron_rps as tr

    params = load_params("tripteron")
    modelgen.urdf_string(params.with_gravity(0.0))
    with pytest.raises(tr.InputError, match="differ from their yaml"):
        modelgen.urdf_string(dataclasses.replace(params, ee_mass=1.0))
