"""The 3-RPS DeNOC internals and the checks behind docs/errata.md (R5-R11).

Tolerances: kinematic identities 1e-12 (m/s, rad/s and their rates; values ~0.1-1); a printed
form "fails" when it is off by more than 1e-3, far above any round-off.
"""

from __future__ import annotations

import numpy as np
import pytest
from reference import denoc
from reference import rps as rps_ref
from test_rps import PARAMS, TRAJECTORIES, random_trajectory

import tripteron_rps as tr
from tripteron_rps.geometry.spatial import rot_to_quat
from tripteron_rps.rps.kinematics import kinematics, singularity_ratio

TOL_KIN = 1e-12
FAIL = 1e-3


@pytest.fixture(scope="module")
def model():
    traj = random_trajectory(21, n=80)
    kin = kinematics(PARAMS, traj.t, traj.q, traj.qd, traj.qdd)
    links = rps_ref.link_states(PARAMS, kin)
    return traj, kin, links, rps_ref.subsystems(PARAMS, kin, links)


def test_denoc_twists_are_the_links_motion(model):
    """t = N theta_dot of each opened subsystem (eqs. 19-29) equals the forward kinematics:
    platform [omega_P; v(B_1)], legs [theta_dot u_k; v(origin)], and likewise the rates."""
    _, kin, links, subs = model
    u = PARAMS.revolute_axes
    for s, k in zip(subs, (1, 2, 0), strict=True):
        w = kin["theta_dot"][:, k:k + 1] * u[k]
        al = kin["theta_ddot"][:, k:k + 1] * u[k]
        x, xd, xdd = kin["x"][:, k], kin["x_dot"][:, k], kin["x_ddot"][:, k]
        lu = kin["d"][:, k:k + 1] - PARAMS.upper.length
        dd, ddd = kin["d_dot"][:, k:k + 1], kin["d_ddot"][:, k:k + 1]
        expect = [(w, np.zeros_like(w), al, np.zeros_like(w)),
                  (w, dd * x + lu * xd, al, ddd * x + 2 * dd * xd + lu * xdd)]
        if k == 0:
            expect.append((kin["omega"], kin["B_dot"][:, 0], kin["alpha"], kin["B_ddot"][:, 0]))
        np.testing.assert_allclose(denoc.matvec(s["N"], np.concatenate(
            [kin["theta_dot"][:, k:k + 1], dd] + ([_eps_dot(kin, links)] if k == 0 else []),
            axis=1)), s["t"].reshape(len(x), -1), atol=TOL_KIN)
        for i, (wi, vi, ali, ai) in enumerate(expect):
            np.testing.assert_allclose(s["t"][:, i], np.c_[wi, vi], atol=TOL_KIN,
                                       err_msg=f"leg {k + 1} link {i}")
            np.testing.assert_allclose(s["t_dot"][:, i], np.c_[ali, ai], atol=TOL_KIN,
                                       err_msg=f"leg {k + 1} link {i} rate")


def _eps_dot(kin, links):
    R3 = links["R_upper"][:, 0]
    e7 = rot_to_quat(np.swapaxes(R3, 1, 2) @ links["R8"])
    w_rel = denoc.matvec(np.swapaxes(R3, 1, 2),
                         kin["omega"] - kin["theta_dot"][:, :1] * PARAMS.revolute_axes[0])
    return denoc.euler_parameter_rates(e7, w_rel)[1]


def test_joint7_rotation_into_world_erratum_R10(model):
    """Eq. (29) prints P_7 = [R21 G*_7; 0]: with #2's axes (x along the leg) in place of #3's
    (z along the leg; R31 = R21 R32) the platform's angular velocity comes out wrong."""
    _, kin, links, subs = model
    s = subs[2]
    e7 = s["e7"]
    R_rel = np.swapaxes(links["R_upper"][:, 0], 1, 2) @ links["R8"]
    eps_dot = _eps_dot(kin, links)
    w3 = s["t"][:, 1, :3]
    good = denoc.matvec(denoc.spherical_motion(links["R_upper"][:, 0], R_rel, e7[:, 0]), eps_dot)
    bad = denoc.matvec(denoc.spherical_motion(links["R_lower"][:, 0], R_rel, e7[:, 0]), eps_dot)
    np.testing.assert_allclose(w3 + good[:, :3], kin["omega"], atol=TOL_KIN)
    assert np.abs(w3 + bad[:, :3] - kin["omega"]).max() > FAIL
    no_rotation = denoc.matvec(denoc.spherical_motion(np.eye(3)[None], R_rel, e7[:, 0]), eps_dot)
    assert np.abs(w3 + no_rotation[:, :3] - kin["omega"]).max() > FAIL  # eq. (5) as printed


def test_subsystem_sizes_and_eq21_erratum_R6_R9(model):
    """Eq. (21): N_I = N_l,I N_d,I = [[p2, 0], [A54 p2, p5]] (12 x 2); eq. (27): theta_dot_III
    has 5 entries (theta_1', d_1' and the 3 Euler-parameter rates of joint 7), so eq. (32)
    has 2 + 2 + 5 = 9 equations for the 3 actuator forces and the 6 multipliers."""
    _, kin, links, subs = model
    assert [s["N"].shape[1:] for s in subs] == [(12, 2), (12, 2), (18, 5)]
    k, s = 1, subs[0]
    p2 = denoc.revolute_motion(np.broadcast_to(PARAMS.revolute_axes[k], kin["x"][:, k].shape))
    p5 = denoc.prismatic_motion(kin["x"][:, k])
    A54 = denoc.twist_propagation(PARAMS.base_points[k] - links["O_upper"][:, k])
    literal = np.zeros_like(s["N"])
    literal[:, :6, :1], literal[:, 6:, :1], literal[:, 6:, 1:] = p2, A54 @ p2, p5
    np.testing.assert_allclose(s["N"], literal, atol=TOL_KIN)


def test_actuator_reaction_is_powerless_in_eq32_erratum_R7(model):
    """Eqs. (23), (30) print w4^e = 0 and w2^e = 0: the actuator's reaction -f x_k on the lower
    leg is left out. It acts along the leg through A_k, so N^T gives it no generalized force
    (eq. 32 is unchanged), but it belongs to the lower leg's Newton-Euler (the rl wrench)."""
    _, kin, _, subs = model
    for s, k in zip(subs, (1, 2, 0), strict=True):
        w = np.zeros(s["t"].shape)
        w[:, 0, 3:] = -kin["x"][:, k]
        gen = np.einsum("nij,ni->nj", s["N"], w.reshape(len(w), -1))
        assert np.abs(gen).max() <= TOL_KIN


def test_parameter_units_erratum_R11():
    """The paper's inertias carry no unit: read as kg mm^2 about O_i they are steel bodies.

    Rods: axial inertia m r^2 / 2 gives r, and m / (pi r^2 L) is the density of steel (7850
    kg/m^3 within 2 %); transverse ~ m L^2 / 3 about the end (1 %). Platform: an equilateral
    plate of circumradius r_p: I_zz = m (sqrt(3) r_p)^2 / 12 (1 %), and the value about ball 1
    is the centroidal one shifted by m r_p^2 exactly (parallel axes, 1e-15).
    """
    P = PARAMS
    for link, L in ((P.lower, P.lower.length), (P.upper, P.upper.length)):
        r = np.sqrt(2 * link.inertia_axial / link.mass)
        assert link.mass / (np.pi * r**2 * L) == pytest.approx(7850, rel=0.02)
        about_end = link.inertia_given[1] if link is P.lower else link.inertia_given[0]
        assert about_end == pytest.approx(link.mass * L**2 / 3, rel=0.01)
    m, rp = P.platform_mass, P.platform_radius
    assert P.platform_inertia_com[2] == pytest.approx(m * 3 * rp**2 / 12, rel=0.01)
    np.testing.assert_allclose(P.platform_inertia_ball1,
                               P.platform_inertia_com + m * rp**2 * np.array([0, 1, 1]),
                               atol=1e-15)
    side, area = np.sqrt(3) * rp, np.sqrt(3) / 4 * 3 * rp**2
    assert side == pytest.approx(0.1732, rel=1e-3) and m / (7850 * area) == pytest.approx(
        0.01, rel=0.02)  # a 10 mm steel plate


def test_paper_literal_trajectory_in_workspace():
    """d_k = 0.300 m + s_k (10 pi/3) mm/s t (t <= 3 s) stays within (0.16, 0.36] m, far from
    singular (sigma ratio > 0.4) and joint 7's e0 far from 0 (> 0.6)."""
    traj = tr.load_trajectory(TRAJECTORIES / "rps_paper_literal.toml")
    assert traj.q.min() > 0.26 and traj.q.max() < 0.34
    kin = kinematics(PARAMS, traj.t, traj.q, traj.qd, traj.qdd)
    assert singularity_ratio(PARAMS, kin["J"], exact=True).min() > 0.4
    subs = rps_ref.subsystems(PARAMS, kin, rps_ref.link_states(PARAMS, kin))
    assert subs[2]["e7"][:, 0].min() > 0.6
