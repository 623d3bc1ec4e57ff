"""Errata of the Tripteron paper (docs/errata.md): each printed form fails a physical
check that the corrected form (the model's) passes.

Each test evaluates the equation as printed (the paper's per-limb form with i, j, k), on eq. (71)
with this project's parameters, and asserts (a) the corrected form passes the check to its tier and
(b) the printed form misses it by at least ``MISS`` (1e-3 in the check's unit: every erratum
found is a visible physical error, not round-off).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import tripteron_cases as tc

from tripteron_rps.errors import WorkspaceError
from tripteron_rps.tripteron.dynamics import kinematics, solve

MISS = 1e-3
I_, J_, K_ = np.eye(3)


@pytest.fixture(scope="module")
def model():
    p = tc.params()
    traj = tc.eq71_trajectory()
    k = kinematics(p, traj.q, traj.qd, traj.qdd)
    return p, traj, k, solve(p, traj)


def lam_of(p, r):
    """Corrected lambda_i = r - c_i - R1_i, shape (3 limbs, N, 3)."""
    out = []
    for limb in p.limbs:
        e = limb.axis
        out.append(r - limb.c - limb.b - ((r - limb.b) @ e)[:, None] * e)  # R1 = b + p e
    return np.stack(out)


def law_of_cosines(p, lam):
    n = np.linalg.norm(lam, axis=-1)
    u, l = p.upper.length, p.lower.length
    return np.arccos((n**2 + u**2 - l**2) / (2 * u * n))


def upper_links(p, r, lam, with_c):
    """u_i by eqs. (9), (10), (14)-(17); `with_c` False is the print (E1), True the correction."""
    _, by, bz = (limb.b + (limb.c if with_c else 0.0) for limb in p.limbs)
    bx = p.limbs[0].b + p.limbs[0].c  # eq. (9) prints (b_x + c_x).j in h2 (and c_x.k = 0)
    x, y, z = r.T
    th = law_of_cosines(p, lam)
    a_x = th[0] + np.arctan((z - bx @ K_) / (y - bx @ J_))  # eq. (9)
    a_y = th[1] + np.arctan((z - by @ K_) / (by @ I_ - x))  # eq. (16)
    a_z = th[2] + np.arctan((bz @ I_ - x) / (bz @ J_ - y))  # eq. (17)
    u = p.upper.length
    return np.stack([u * (np.cos(a_x)[:, None] * J_ + np.sin(a_x)[:, None] * K_),    # eq. (10)
                     u * (-np.cos(a_y)[:, None] * I_ + np.sin(a_y)[:, None] * K_),   # eq. (14)
                     u * (-np.cos(a_z)[:, None] * J_ - np.sin(a_z)[:, None] * I_)]), (a_y, a_z)


def test_E1_eqs16_17_atan_omits_c(model):
    p, traj, k, _ = model
    lam = lam_of(p, traj.q)
    for with_c, ok in ((True, True), (False, False)):
        u, _ = upper_links(p, traj.q, lam, with_c)
        closure = np.abs(np.linalg.norm(lam - u, axis=-1) - p.lower.length).max(axis=1)  # [m]
        if ok:
            assert closure.max() <= tc.TOL_EXACT, f"E1 corrected: |lambda - u| - l = {closure}"
            assert np.abs(u - k.u).max() <= tc.TOL_EXACT, "E1 corrected: not the model's branch"
        else:
            assert closure[0] <= tc.TOL_EXACT, "E1: eq. (9) (x limb) is printed right"
            assert min(closure[1], closure[2]) >= MISS, f"E1 printed: closure misses {closure}"


def test_E2_eqs18_19_lambda_omits_c(model):
    p, traj, k, _ = model
    x, y, z = traj.q.T
    zero = np.zeros_like(x)
    by, bz = p.limbs[1].b, p.limbs[2].b
    printed = {1: np.stack([x, zero, z], 1) - by + (by @ J_) * J_,  # eq. (18)
               2: np.stack([x, y, zero], 1) - bz + (bz @ K_) * K_}  # eq. (19)
    for i, lam_printed in printed.items():
        # lambda must run from R1 to the EE joint r - c_i.
        miss = np.abs(k.r1[i] + lam_printed - k.q_ee[i]).max()
        fixed = np.abs(k.r1[i] + lam_printed - p.limbs[i].c - k.q_ee[i]).max()
        assert fixed <= tc.TOL_EXACT and miss >= MISS, f"E2 limb {p.limbs[i].name}: {miss}"


def test_E3_eqs20_21_lower_link_unit_vectors(model):
    p, traj, k, _ = model
    lam = lam_of(p, traj.q)
    u, (a_y, a_z) = upper_links(p, traj.q, lam, True)
    uy = uz = p.upper.length
    l_y = lam[1] - uy * (np.cos(a_y)[:, None] * J_ + np.sin(a_y)[:, None] * K_)  # eq. (20)
    l_z = lam[2] - uz * (np.cos(a_z)[:, None] * J_ + np.sin(a_z)[:, None] * K_)  # eq. (21)
    for i, l_printed in ((1, l_y), (2, l_z)):
        miss = np.abs(np.linalg.norm(l_printed, axis=-1) - p.lower.length).max()
        fixed = np.abs(np.linalg.norm(lam[i] - u[i], axis=-1) - p.lower.length).max()
        assert fixed <= tc.TOL_EXACT and miss >= MISS, f"E3 limb {p.limbs[i].name}: {miss}"
        assert np.abs(lam[i] - u[i] - k.l[i]).max() <= tc.TOL_EXACT


def test_E4_single_rate_label_fails_finite_differences(model):
    """Eqs. (34), (40), (41) print one label omega_i for both links' rates."""
    p, _, _, _ = model
    t = np.linspace(0.1, 3.0, 301)
    e = np.array([limb.axis for limb in p.limbs])[:, None, :]
    k = kinematics(p, *tc.eq71(t))
    r_dd = tc.eq71(t)[2]
    den = (np.cross(e, k.u) * k.l).sum(-1)  # (e x u).l
    u_l = (k.u * k.l).sum(-1)
    printed = (k.omega_u**2 * u_l + k.omega_u**2 * p.lower.length**2
               + (k.l * r_dd).sum(-1)) / den
    corrected = (k.omega_u**2 * u_l + k.omega_l**2 * p.lower.length**2
                 + (k.l * r_dd).sum(-1)) / den
    fd = tc.derivative5(lambda s: kinematics(p, *tc.eq71(s)).omega_u, t)
    assert np.abs(fd - corrected).max() <= tc.TOL_FD
    assert np.abs(fd - k.alpha_u).max() <= tc.TOL_FD
    assert np.abs(fd - printed).max() >= MISS


def test_E5_eqs36_37_44_47_extra_length_factor(model):
    p, _, _, _ = model
    t = np.linspace(0.1, 3.0, 301)
    e = np.array([limb.axis for limb in p.limbs])[:, None, :]
    k = kinematics(p, *tc.eq71(t))
    w = lambda x: x[..., None]  # noqa: E731
    u_dd = w(k.alpha_u) * np.cross(e, k.u) - w(k.omega_u**2) * k.u
    l_dd = w(k.alpha_l) * np.cross(e, k.l) - w(k.omega_l**2) * k.l
    slider = w(k.pdd) * e
    gu, gl, len_u, len_l = (p.upper.com_ratio, p.lower.com_ratio, p.upper.length,
                            p.lower.length)
    printed_u = slider + gu * len_u * u_dd  # eqs. (36), (44), (46)
    printed_l = slider + gl * len_l * l_dd + u_dd  # eqs. (37), (45), (47)
    fd_u = tc.derivative5(lambda s: kinematics(p, *tc.eq71(s)).v_u, t)
    fd_l = tc.derivative5(lambda s: kinematics(p, *tc.eq71(s)).v_l, t)
    assert np.abs(fd_u - k.a_u).max() <= tc.TOL_FD and np.abs(fd_l - k.a_l).max() <= tc.TOL_FD
    assert np.abs(fd_u - printed_u).max() >= MISS and np.abs(fd_l - printed_l).max() >= MISS


def force_parts(p, k, out):
    """F^a, F^n of eqs. (53)-(55) from the model's F_le, and the bracket of eq. (52)."""
    f_le = tc.columns(out, "le_f")
    e = np.array([limb.axis for limb in p.limbs])[:, None, :]
    n_l = np.cross(e, k.l_hat)
    return f_le, (f_le * k.l_hat).sum(-1), (f_le * n_l).sum(-1), e


def eq52_residual(p, k, f_a, f_n, e, g):
    """((l + u) x e).F_le - RHS of eq. (52) [N m], for F_le = F^a e_l + F^n (e x e_l) (+F^e e)."""
    up, lo = p.upper, p.lower
    gk = np.array([0.0, 0.0, g])
    f_le = f_a[..., None] * k.l_hat + f_n[..., None] * np.cross(e, k.l_hat)
    lhs = (np.cross(k.l + k.u, e) * f_le).sum(-1)
    rhs = ((np.cross(e, lo.com_ratio * k.l + k.u) * lo.mass * (k.a_l + gk)).sum(-1)
           + lo.inertia_com[1] * k.alpha_l + up.inertia_com[1] * k.alpha_u
           + up.mass * up.com_ratio * (np.cross(e, k.u) * (k.a_u + gk)).sum(-1))
    return lhs - rhs


def printed_f_a(p, k, f_n, e, g, i_u_sign):
    """Eqs. (57), (60), (61) as printed, the I_l term read as I_l alpha_l (u.e_l)/l.

    `i_u_sign` is the net coefficient of I_u alpha_u the print leaves: 0 in eq. (57) (the term
    is printed twice with opposite signs), -1 in eqs. (60), (61); the correction is +1.
    """
    up, lo = p.upper, p.lower
    gk = np.array([0.0, 0.0, g])
    den = (np.cross(k.l_hat, k.u) * e).sum(-1)  # (e_l x u).e
    u_el = (k.u * k.l_hat).sum(-1)
    num = (up.mass * up.com_ratio * (np.cross(e, k.u) * (k.a_u + gk)).sum(-1)
           - lo.inertia_com[1] * k.alpha_l * u_el / lo.length
           + i_u_sign * up.inertia_com[1] * k.alpha_u
           + lo.mass * (np.cross(e, k.u - lo.com_ratio * u_el[..., None] * k.l_hat)
                        * (k.a_l + gk)).sum(-1))
    return num / den


@pytest.mark.parametrize("erratum,limbs,sign", [("E6", [0], 0.0), ("E7", [1, 2], -1.0)])
def test_E6_E7_eqs57_60_61_upper_link_inertia_term(model, erratum, limbs, sign):
    p, _, k, out = model
    _, f_a, f_n, e = force_parts(p, k, out)
    res_model = eq52_residual(p, k, f_a, f_n, e, p.gravity)
    assert np.abs(res_model).max() <= tc.TOL_WRENCH, f"{erratum}: model fails eq. (52)"
    fixed = eq52_residual(p, k, printed_f_a(p, k, f_n, e, p.gravity, 1.0), f_n, e, p.gravity)
    assert np.abs(fixed).max() <= tc.TOL_WRENCH, f"{erratum}: corrected form fails eq. (52)"
    assert np.abs(printed_f_a(p, k, f_n, e, p.gravity, 1.0) - f_a).max() <= tc.TOL_WRENCH
    printed = eq52_residual(p, k, printed_f_a(p, k, f_n, e, p.gravity, sign), f_n, e, p.gravity)
    for i in limbs:
        assert np.abs(printed[i]).max() >= MISS, f"{erratum} limb {p.limbs[i].name}: {printed}"


def test_E8_eqs62_66_ee_gravity_and_dots(model):
    p, traj, k, out = model
    f_le, f_a, f_n, e = force_parts(p, k, out)
    el = k.l_hat
    fa_x, fa_y, fa_z = f_a
    fn_x, fn_y, fn_z = f_n
    xdd, ydd, zdd = traj.qdd.T * p.ee_mass
    # eqs. (64)-(66), the printed crosses (j x e_lz), (k x e_lx) read as dots.
    printed = np.stack([
        xdd + fn_z * (el[2] @ J_) - fa_y * (el[1] @ I_) - fa_z * (el[2] @ I_) - fn_y * (el[1] @ K_),
        ydd + fn_x * (el[0] @ K_) - fa_x * (el[0] @ J_) - fa_z * (el[2] @ J_) - fn_z * (el[2] @ I_),
        zdd + fn_y * (el[1] @ I_) - fa_x * (el[0] @ K_) - fa_y * (el[1] @ K_) - fn_x * (el[0] @ J_),
    ])
    along = (f_le * e).sum(-1)  # the model's F^e_i
    corrected = printed + np.array([0.0, 0.0, p.ee_mass * p.gravity])[:, None]
    assert np.abs(corrected - along).max() <= tc.TOL_WRENCH, "E8: corrected (64)-(66)"
    # EE Newton: sum F_le - m_EE g z_hat = m_EE rdd, with F^e as printed.
    f_printed = f_le + (printed - along)[..., None] * e
    miss = np.abs(f_printed.sum(0) - p.ee_mass * (traj.qdd + [0.0, 0.0, p.gravity])).max()
    assert miss >= MISS, f"E8: printed misses EE Newton by {miss:.3e} N"
    assert miss == pytest.approx(p.ee_mass * p.gravity, rel=1e-12)


def test_eqs59_61_z_limb_without_gravity_are_right(model):
    """Not an erratum: for the z limb (e = k), (e_lz x k).k = 0 and (k x v).k = 0, so eqs. (59),
    (61) may drop g; the model, which keeps g for every limb, agrees with them."""
    p, _, k, out = model
    _, f_a, f_n, e = force_parts(p, k, out)
    lo = p.lower
    printed_59 = (lo.mass * lo.com_ratio * (np.cross(k.l_hat[2], K_) * k.a_l[2]).sum(-1)
                  - lo.inertia_com[1] * k.alpha_l[2] / lo.length)
    assert np.abs(printed_59 - f_n[2]).max() <= tc.TOL_WRENCH
    no_g = printed_f_a(p, k, f_n, e, 0.0, 1.0)[2]
    assert np.abs(no_g - f_a[2]).max() <= tc.TOL_WRENCH


def test_E9_table1_single_base_vector_cannot_reach_eq71():
    p = tc.params()
    table1_b = np.array([0.0, 0.04, 0.063])  # printed for every limb
    limbs = tuple(dataclasses.replace(limb, b=table1_b) for limb in p.limbs)
    with pytest.raises(WorkspaceError) as info:
        solve(dataclasses.replace(p, limbs=limbs), tc.eq71_trajectory())
    assert info.value.limb == "z" and "out of reach" in info.value.message, str(info.value)
    solve(p, tc.eq71_trajectory())  # this project's b_i reach it
