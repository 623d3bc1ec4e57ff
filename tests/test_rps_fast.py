"""The fast form of the 3-RPS model against the reference forms it replaces.

Closed-form solves with the closure Jacobian against LAPACK; the component-first helpers
(`tripteron_rps.geometry.soa`) against `geometry.spatial` and scipy; the leg-batched twists of
`rps.dynamics` against the subsystem-by-subsystem DeNOC recursion with the matrices N
(`rps_ref.subsystems`); and eq. (32) itself, assembled here the literal way (9 x 9, N^T of every
unknown's unit wrench, M of eq. 9 as a 6 x 6 matrix), satisfied by the model's actuator forces
and multipliers.

Tolerances: relative round-off of well-conditioned 6 x 6 solves (cond(J) < 1e3 here) 1e-12;
exact algebraic identities 1e-14 (values ~1); twists 1e-12 (as `test_rps_errata`); generalized
forces 1e-10 N, N m (as `test_rps`).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from reference import denoc
from reference import rps as rps_ref
from scipy.spatial.transform import Rotation
from test_rps import PARAMS, TOL_WRENCH, random_trajectory

import tripteron_rps as tr
from tripteron_rps import rps
from tripteron_rps.geometry import soa
from tripteron_rps.geometry.spatial import quat_to_rot, rot_to_quat
from tripteron_rps.rps import closure as rps_closure
from tripteron_rps.rps import continuation as rc
from tripteron_rps.rps import dynamics as rps_dynamics
from tripteron_rps.rps import kinematics as rk
from tripteron_rps.rps.kinematics import kinematics, singularity_ratio

TOL_SOLVE = 1e-12  # relative
TOL_EXACT = 1e-14
TOL_KIN = 1e-12


def random_poses(seed, n=200, spread=0.02):
    """Seeded poses near the level home pose, not closed (as inside a Newton iteration)."""
    rng = np.random.default_rng(seed)
    h = np.sqrt(PARAMS.home_leg_length**2 - (PARAMS.base_radius - PARAMS.platform_radius) ** 2)
    p = np.array([0.0, 0.0, h]) + spread * rng.standard_normal((n, 3))
    e = Rotation.from_rotvec(5 * spread * rng.standard_normal((n, 3))).as_quat()[:, [3, 0, 1, 2]]
    return p, e


def test_closed_form_solve_and_determinant_match_lapack():
    """`solve_jacobian` is J^-1 (rigid ball triangle + per-leg planes), det J = -det_s, and the
    singularity bound from them is the one `singularity_ratio` computes with LAPACK."""
    p, e = random_poses(1)
    rng = np.random.default_rng(2)
    R = quat_to_rot(e)
    _, J, *_ = rk.constraint_jacobian(PARAMS, p, R)
    assert np.linalg.cond(J).max() < 1e3
    ev = rps_closure.closure(PARAMS, p.T, soa.to_components_first(R, "matrix"), 0.0)
    f = rps_closure.factorize(PARAMS, ev)
    rhs = rng.standard_normal((len(p), 6))
    dp, dth = rps_closure.solve_jacobian(f, rhs[:, :3].T, rhs[:, 3:].T)
    ref = np.linalg.solve(J, rhs[..., None])[..., 0]
    got = np.concatenate([dp, dth]).T
    assert (np.abs(got - ref).max(axis=1) / np.abs(ref).max(axis=1)).max() <= TOL_SOLVE
    det = np.linalg.det(J)
    assert (np.abs(-f["det"] - det) / np.abs(det)).max() <= TOL_SOLVE
    Js = J.copy()
    Js[:, :, 3:] /= PARAMS.platform_radius
    bound = np.abs(np.linalg.det(Js)) / np.einsum("nij,nij->n", Js, Js) ** 3
    np.testing.assert_allclose(rps_closure.ratio_bound(PARAMS, f, ev), bound, rtol=TOL_SOLVE,
                               atol=0)


def test_component_first_helpers():
    """soa's quaternion, rotation and small-system helpers equal the samples-first ones."""
    rng = np.random.default_rng(3)
    rot = Rotation.random(300, random_state=4)
    e = rot.as_quat()[:, [3, 0, 1, 2]]
    e[::3] = rot_to_quat(rot.as_matrix()[::3])  # e0 >= 0 for a third, the rest either sign
    R = quat_to_rot(e)
    Rc = soa.to_components_first(R, "matrix")
    np.testing.assert_array_equal(soa.to_samples_first(Rc, "matrix"), R)
    np.testing.assert_allclose(soa.quat_to_rot(e.T), Rc, atol=TOL_EXACT, rtol=0)
    np.testing.assert_allclose(soa.rot_to_quat(Rc).T, rot_to_quat(R), atol=TOL_EXACT, rtol=0)
    assert (np.trace(R, axis1=1, axis2=2) < 0).any()  # both branches of soa.rot_to_quat
    e2 = Rotation.random(300, random_state=5).as_quat()[:, [3, 0, 1, 2]]
    product = Rotation.from_quat(e, scalar_first=True) * Rotation.from_quat(e2, scalar_first=True)
    np.testing.assert_allclose(soa.quat_mul(e.T, e2.T).T, product.as_quat(scalar_first=True),
                               atol=TOL_EXACT)
    phi = rng.standard_normal((300, 3)) * np.logspace(-12, 0, 300)[:, None]
    ref = Rotation.from_rotvec(phi).as_quat()[:, [3, 0, 1, 2]]
    np.testing.assert_allclose(soa.rotvec_quat(phi.T).T, ref, atol=TOL_EXACT, rtol=0)
    a, b = rng.standard_normal((2, 300, 3))
    np.testing.assert_allclose(soa.cross(a.T, b.T).T, np.cross(a, b), atol=TOL_EXACT)
    np.testing.assert_allclose(soa.matvec_t(Rc, a.T).T, np.einsum("nji,nj->ni", R, a),
                               atol=TOL_EXACT)
    np.testing.assert_allclose(soa.matmul_t(Rc, Rc), np.eye(3)[..., None] + 0 * Rc,
                               atol=TOL_EXACT)
    M = rng.standard_normal((300, 4, 4)) + 3 * np.eye(4)
    r = rng.standard_normal((300, 4))
    y, det = soa.solve4(np.moveaxis(M, 0, -1), r.T)
    np.testing.assert_allclose(y.T, np.linalg.solve(M, r[..., None])[..., 0], rtol=0,
                               atol=TOL_SOLVE * np.abs(y).max())
    np.testing.assert_allclose(det, np.linalg.det(M), rtol=TOL_SOLVE, atol=0)


def test_hermite_predictor_is_fifth_order():
    """The coarse-to-fine predictor is exact on quintics, and on a densely sampled smooth
    trajectory (h = 16 x 2e-4 s: bound h^6 |p^(6)| / 46080 ~ 1e-17 m, where a second-order
    Taylor step would miss by ~1e-9 m) it lands on the solved poses to round-off, so the fine
    Newton has nothing left to do."""
    c = np.random.default_rng(6).standard_normal((2, 6))
    polys = [np.polynomial.Polynomial(ci) for ci in c]
    t0, h = 0.3, 0.7
    y = [tuple(np.array([q.deriv(k)(t) for q in polys])[:, None] for k in range(3))
         for t in (t0, t0 + h)]
    s = np.linspace(0.0, 1.0, 11)
    got = rc._hermite(s, h, *y)
    np.testing.assert_allclose(got, np.array([q(t0 + h * s) for q in polys]), atol=TOL_EXACT)
    traj = random_trajectory(7, n=10_001)
    kin = kinematics(PARAMS, traj.t, traj.q, traj.qd, traj.qdd)
    d = soa.to_components_first(traj.q)
    coarse = rc._coarse(PARAMS, d, soa.to_components_first(traj.qd),
                        soa.to_components_first(traj.qdd))
    p, e = rc._predict(PARAMS, traj.t, d, coarse, slice(0, traj.t.size))
    assert np.abs(p.T - kin["p"]).max() <= TOL_EXACT
    assert np.abs(np.abs((e.T * kin["e"]).sum(axis=1)) - 1).max() <= TOL_EXACT


def test_blocks_and_coarse_path_equal_single_samples():
    """A long call (coarse poses, Hermite predictions, several blocks) equals one-sample calls
    (continuation from home) at the block seams and the ends: same branch, 1e-10."""
    traj = random_trajectory(8, n=9000)
    assert traj.t.size > 2 * rc.BLOCK
    batch = rps.solve(PARAMS, traj)
    for i in (0, rc.BLOCK - 1, rc.BLOCK, 2 * rc.BLOCK, traj.t.size - 1):
        one = tr.Trajectory.from_arrays("rps", traj.t[i:i + 1], traj.q[i:i + 1],
                                        traj.qd[i:i + 1], traj.qdd[i:i + 1])
        np.testing.assert_allclose(rps.solve(PARAMS, one)[0], batch[i], atol=TOL_WRENCH, rtol=0,
                                   err_msg=f"row {i}")


@pytest.fixture(scope="module")
def model():
    traj = random_trajectory(9, n=150, gravity=9.81)
    kin = kinematics(PARAMS, traj.t, traj.q, traj.qd, traj.qdd)
    links = rps_ref.link_states(PARAMS, kin)
    return traj, kin, links, rps_ref.subsystems(PARAMS, kin, links)


def test_leg_batched_twists_equal_the_subsystem_recursion(model):
    """`rps.dynamics.twists` (all legs at once, Q G* = (R8 + R3)/e0) = `rps_ref.subsystems`."""
    traj, kin, _, subs = model
    fast = rps_dynamics.twists(PARAMS, rk._kinematics(PARAMS, traj.t, traj.q, traj.qd,
                                                        traj.qdd))
    sf = soa.to_samples_first
    w, al = sf(fast["w_leg"]), sf(fast["al_leg"])
    v_u, acc_u = sf(fast["v_upper"]), sf(fast["acc_upper"])
    for s, k in zip(subs, (1, 2, 0), strict=True):
        np.testing.assert_allclose(s["t"][:, 0], np.c_[w[:, k], np.zeros_like(w[:, k])],
                                   atol=TOL_KIN, rtol=0)
        np.testing.assert_allclose(s["t"][:, 1], np.c_[w[:, k], v_u[:, k]], atol=TOL_KIN, rtol=0)
        np.testing.assert_allclose(s["t_dot"][:, 1], np.c_[al[:, k], acc_u[:, k]], atol=TOL_KIN,
                                   rtol=0)
    np.testing.assert_allclose(subs[2]["t"][:, 2], np.c_[sf(fast["w8"]), sf(fast["v8"])],
                               atol=TOL_KIN, rtol=0)
    np.testing.assert_allclose(subs[2]["t_dot"][:, 2], np.c_[sf(fast["al8"]), sf(fast["acc8"])],
                               atol=TOL_KIN, rtol=0)
    np.testing.assert_allclose(sf(fast["e7"]), subs[2]["e7"], atol=TOL_EXACT, rtol=0)
    np.testing.assert_allclose(sf(fast["QG"], "matrix"), subs[2]["motions"][2][:, :3],
                               atol=TOL_KIN, rtol=0)


def _point_force(f, at, about):
    return np.concatenate([np.cross(at - about, f), f], axis=-1)


def test_model_solves_eq32_assembled_literally(model):
    """K z = N^T w* with K the 9 x 9 matrix of eq. (32): columns N^T of the unit wrenches of
    f_p4..f_p6 (on the upper leg along x_k, reaction on the lower leg) and of the multiplier
    components (frames #5, #7), and w* = M t_dot + W M E t - w^g with M the 6 x 6 matrix of
    eq. (9) (errata R4, R7, R8); z from `rps_ref.inverse_dynamics`."""
    traj, kin, links, subs = model
    P, g = PARAMS, np.array([0.0, 0.0, -traj.gravity])
    dyn = rps_ref.inverse_dynamics(P, kin, traj.gravity)
    x, B, O_u = kin["x"], kin["B"], links["O_upper"]
    ns = len(x)
    lo, up = P.lower, P.upper
    K, b = [], []
    for s, k in zip(subs, (1, 2, 0), strict=True):
        rod = rps_dynamics._axisym_inertia
        parts = [(lo, links["d_lower"][:, k],
                  rod(x[:, k], lo.inertia_axial, lo.inertia_transverse)),
                 (up, links["d_upper"][:, k],
                  rod(x[:, k], up.inertia_axial, up.inertia_transverse))]
        masses = [lo.mass, up.mass]
        if k == 0:
            I8 = kin["R"] @ (P.platform_inertia_com[:, None] * np.swapaxes(kin["R"], 1, 2))
            parts.append((None, links["d8"], I8))
            masses.append(P.platform_mass)
        star = []
        for i, ((_, d, Ic), m) in enumerate(zip(parts, masses, strict=True)):
            M = denoc.mass_matrix(denoc.inertia_about_origin(Ic, m, d), m, d)
            star.append(denoc.newton_euler(M, s["t"][:, i], s["t_dot"][:, i])
                        - denoc.gravity_wrench(m, d, g))
        b.append(np.einsum("sij,si->sj", s["N"], np.concatenate(star, axis=1)))
        unit = np.zeros((ns, 9, len(parts), 6))
        unit[:, k, 1, 3:], unit[:, k, 0, 3:] = x[:, k], -x[:, k]
        if k > 0:
            for c in range(3):
                f = links["R_upper"][:, k, :, c]
                unit[:, 3 * k + c, 1] = _point_force(f, B[:, k], O_u[:, k])
        else:
            for kk in (1, 2):
                for c in range(3):
                    f = links["R_upper"][:, kk, :, c]
                    unit[:, 3 * kk + c, 2] = _point_force(-f, B[:, kk], B[:, 0])
        K.append(np.einsum("sij,scj->sic", np.swapaxes(s["N"], 1, 2), unit.reshape(ns, 9, -1)))
    K, b = np.concatenate(K, axis=1), np.concatenate(b, axis=1)
    z = np.concatenate([dyn["act"], dyn["f85"], dyn["f87"]], axis=1)
    assert np.abs(np.einsum("sij,sj->si", K, z) - b).max() <= TOL_WRENCH
    out = rps.solve(P, traj)  # the public table carries the same forces
    np.testing.assert_array_equal(out[:, 11:14], dyn["act"])


def test_singularity_ratio_is_a_lower_bound_and_exact_where_it_decides():
    """`kinematics`' ratio (closed-form det bound) never exceeds the SVD ratio; samples under a
    threshold are judged by the SVD ratio (the first one is reported)."""
    traj = random_trajectory(10, n=40)
    kin = kinematics(PARAMS, traj.t, traj.q, traj.qd, traj.qdd)
    exact = singularity_ratio(PARAMS, kin["J"], exact=True)
    assert (kin["ratio"] <= exact * (1 + TOL_SOLVE)).all()
    tol = float(np.median(exact))
    with pytest.raises(tr.WorkspaceError) as exc:
        kinematics(dataclasses.replace(PARAMS, singular_tol=tol), traj.t, traj.q, traj.qd,
                   traj.qdd)
    assert exc.value.t == pytest.approx(traj.t[int(np.argmax(exact < tol))])
