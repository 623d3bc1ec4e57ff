"""DeNOC building blocks (`tripteron_rps.denoc`, `denoc_chain`) against independent mechanics.

The reference is a textbook recursive Newton-Euler (Luh, Walker and Paul 1980) written here
from scratch: CoM accelerations forward, forces and moments about each joint backward,
rotations from scipy, the spherical joint's angular velocity from the quaternion product
omega = 2 (de/dt * e^-1). It shares no code with the model beyond numpy.

Tolerances: joint forces 1e-10 N m (values ~1-50, so ~1e5 ulp); kinematic identities 1e-12;
finite differences h = 1e-6 s: truncation ~h^2 |x'''| ~ 1e-11, round-off eps |x| / h ~ 1e-10,
so 1e-7.
"""

from __future__ import annotations

import numpy as np
import pytest
from reference import denoc
from reference.denoc_chain import OpenChain, chain_inverse_dynamics, chain_mass_matrix, chain_state
from scipy.spatial.transform import Rotation

from tripteron_rps.rps import denoc as fast

TOL_FORCE = 1e-10  # [N, N m]
TOL_KIN = 1e-12
TOL_FD = 1e-7
G = np.array([0.0, 0.0, -9.81])


def random_chain(seed, joints=("revolute", "spherical", "prismatic", "revolute", "spherical",
                               "prismatic"), parent=(-1, 0, 1, 1, 3, 0)):
    """A seeded tree (links 2 and 3 both hang on link 1; link 5 on the base link 0)."""
    rng = np.random.default_rng(seed)
    n = len(joints)
    axes = rng.normal(size=(n, 3))
    A = rng.normal(size=(n, 3, 3))
    inertia = np.einsum("nij,nkj->nik", A, A) * 0.05 + 0.01 * np.eye(3)
    return OpenChain(parent=tuple(parent), joint=tuple(joints),
                     placement_rot=Rotation.random(n, random_state=seed).as_matrix(),
                     placement_pos=rng.uniform(-0.4, 0.4, (n, 3)),
                     axis=axes / np.linalg.norm(axes, axis=1, keepdims=True),
                     mass=rng.uniform(0.5, 3.0, n), com=rng.uniform(-0.2, 0.2, (n, 3)),
                     inertia_com=inertia)


def random_state(chain, seed, ns=25):
    rng = np.random.default_rng(seed)
    q, qd, qdd = (rng.normal(size=(ns, chain.nv)) for _ in range(3))
    col = 0
    for kind, k in zip(chain.joint, chain.dof, strict=True):
        if kind == "spherical":  # |eps| < 0.9 so that e0 > 0.43
            q[:, col:col + 3] *= 0.3
        col += k
    return q, qd, qdd


def quat_rate_omega(eps, eps_d, eps_dd):
    """Relative angular velocity and its rate (parent-frame components) from the vector part
    of unit Euler parameters, by omega = 2 vec(e_dot * conj(e)) (Hamilton product)."""
    e0 = np.sqrt(1 - eps @ eps)
    e0_d = -eps @ eps_d / e0
    e0_dd = -(eps_d @ eps_d + eps @ eps_dd + e0_d**2) / e0

    def vec_mul_conj(a0, a, b0, b):  # vector part of (a0, a) * (b0, -b)
        return -a0 * b + b0 * a - np.cross(a, b)

    return (2 * vec_mul_conj(e0_d, eps_d, e0, eps), 2 * vec_mul_conj(e0_dd, eps_dd, e0, eps),
            np.r_[e0, eps])


def reference_rne(chain, q, qd, qdd, g=G):
    """Recursive Newton-Euler for one sample; returns the generalized forces, shape (nv,)."""
    n = len(chain.parent)
    R, O, w, al, vO, aO, S, col = [None] * n, [None] * n, [None] * n, [None] * n, [None] * n, \
        [None] * n, [None] * n, 0
    cols = []
    for i, (p, kind) in enumerate(zip(chain.parent, chain.joint, strict=True)):
        k = {"spherical": 3}.get(kind, 1)
        qi, qdi, qddi = q[col:col + k], qd[col:col + k], qdd[col:col + k]
        cols.append(slice(col, col + k))
        col += k
        Rp, Op = (np.eye(3), np.zeros(3)) if p < 0 else (R[p], O[p])
        wp, alp, vp, ap = (np.zeros(3),) * 4 if p < 0 else (w[p], al[p], vO[p], aO[p])
        Q = Rp @ chain.placement_rot[i]
        Oi = Op + Rp @ chain.placement_pos[i]
        u = Q @ chain.axis[i]
        r = Oi - Op
        vi = vp + np.cross(wp, r)
        ai = ap + np.cross(alp, r) + np.cross(wp, np.cross(wp, r))
        if kind == "revolute":
            R[i] = Q @ Rotation.from_rotvec(chain.axis[i] * qi[0]).as_matrix()
            w[i], al[i] = wp + u * qdi[0], alp + u * qddi[0] + np.cross(wp, u) * qdi[0]
            S[i] = ("moment", u[:, None])
        elif kind == "prismatic":
            R[i] = Q
            Oi = Oi + u * qi[0]
            vi = vp + np.cross(wp, Oi - Op) + u * qdi[0]
            ai = (ap + np.cross(alp, Oi - Op) + np.cross(wp, np.cross(wp, Oi - Op))
                  + u * qddi[0] + 2 * np.cross(wp, u) * qdi[0])
            w[i], al[i] = wp, alp
            S[i] = ("force", u[:, None])
        else:
            om, om_d, e = quat_rate_omega(qi, qdi, qddi)
            R[i] = Q @ Rotation.from_quat(np.r_[e[1:], e[0]]).as_matrix()  # scipy: scalar last
            w[i] = wp + Q @ om
            al[i] = alp + Q @ om_d + np.cross(wp, Q @ om)
            # omega_rel is linear in eps_dot: its Jacobian column by column
            jac = np.column_stack([quat_rate_omega(qi, np.eye(3)[c], np.zeros(3))[0]
                                   for c in range(3)])
            S[i] = ("moment", Q @ jac)
        O[i], vO[i], aO[i] = Oi, vi, ai
    F, Nm = [None] * n, [None] * n
    tau = np.zeros(chain.nv)
    for i in reversed(range(n)):
        c = R[i] @ chain.com[i]
        Ic = R[i] @ chain.inertia_com[i] @ R[i].T
        aC = aO[i] + np.cross(al[i], c) + np.cross(w[i], np.cross(w[i], c))
        F[i] = chain.mass[i] * (aC - g)
        Nm[i] = Ic @ al[i] + np.cross(w[i], Ic @ w[i]) + np.cross(c, F[i])
        for j in (j for j, p in enumerate(chain.parent) if p == i):
            F[i] = F[i] + F[j]
            Nm[i] = Nm[i] + Nm[j] + np.cross(O[j] - O[i], F[j])
        kind, Si = S[i]
        tau[cols[i]] = Si.T @ (Nm[i] if kind == "moment" else F[i])
    return tau


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_open_chain_against_recursive_newton_euler(seed):
    """DeNOC N^T (M t_dot + W M E t - w^e) equals the independent recursive Newton-Euler."""
    chain = random_chain(seed)
    q, qd, qdd = random_state(chain, seed + 10)
    tau, _ = chain_inverse_dynamics(chain, q, qd, qdd, G)
    ref = np.array([reference_rne(chain, *s) for s in zip(q, qd, qdd, strict=True)])
    assert np.abs(ref).max() > 1.0
    np.testing.assert_allclose(tau, ref, atol=TOL_FORCE, rtol=0, err_msg=f"seed {seed}")


def test_serial_revolute_chain_and_batch_rows():
    """A plain serial 5R chain agrees too, and each batch row equals its single-sample call."""
    chain = random_chain(7, joints=("revolute",) * 5, parent=(-1, 0, 1, 2, 3))
    q, qd, qdd = random_state(chain, 8, ns=10)
    tau, _ = chain_inverse_dynamics(chain, q, qd, qdd, G)
    for i in range(10):
        np.testing.assert_allclose(tau[i], reference_rne(chain, q[i], qd[i], qdd[i]),
                                   atol=TOL_FORCE, rtol=0)
        one, _ = chain_inverse_dynamics(chain, q[i:i + 1], qd[i:i + 1], qdd[i:i + 1], G)
        np.testing.assert_allclose(one[0], tau[i], atol=1e-12, rtol=0)


def test_n_matrices_and_twists():
    """t = N_l N_d theta_dot (eqs. 6-7): the recursion, n_matrix and the explicit product agree,
    N_l is block lower-triangular with A_ik = A_ij A_jk, and the twists are those of rigid
    bodies: v(O_i) from finite differences of the origins, omega from R_dot R^T."""
    chain = random_chain(3)
    q, qd, qdd = random_state(chain, 4, ns=6)
    st = chain_state(chain, q, qd, qdd)
    par, O = chain.parent, st["origins"]
    Nl, Nd = denoc.n_lower(par, O), denoc.n_diag(st["motions"])
    np.testing.assert_allclose(Nl @ Nd, denoc.n_matrix(par, O, st["motions"]), atol=TOL_KIN)
    np.testing.assert_allclose(denoc.matvec(st["N"], qd), st["t"].reshape(6, -1), atol=TOL_KIN)
    A = lambda i, j: Nl[:, 6 * i:6 * i + 6, 6 * j:6 * j + 6]  # noqa: E731
    np.testing.assert_allclose(A(4, 1), A(4, 3) @ A(3, 1), atol=TOL_KIN)
    assert np.all(A(2, 3) == 0) and np.all(A(5, 1) == 0)  # not an ancestor: O
    h = 1e-6
    sp, sm = (chain_state(chain, q + s * h * qd + 0.5 * h * h * qdd, qd + s * h * qdd, qdd)
              for s in (1.0, -1.0))
    np.testing.assert_allclose((sp["origins"] - sm["origins"]) / (2 * h), st["t"][..., 3:],
                               atol=TOL_FD)
    Rd = (sp["R"] - sm["R"]) / (2 * h) @ np.swapaxes(st["R"], -1, -2)
    np.testing.assert_allclose(np.stack([Rd[..., 2, 1], Rd[..., 0, 2], Rd[..., 1, 0]], -1),
                               st["t"][..., :3], atol=TOL_FD)
    np.testing.assert_allclose((sp["t"] - sm["t"]) / (2 * h), st["t_dot"], atol=TOL_FD)


def test_mass_matrix_symmetric_positive_and_consistent():
    """N^T M N (Saha 1997) is symmetric positive definite and is the qdd-linear part of tau."""
    chain = random_chain(5)
    q, _, _ = random_state(chain, 6, ns=4)
    Mq = chain_mass_matrix(chain, q)
    np.testing.assert_allclose(Mq, np.swapaxes(Mq, 1, 2), atol=TOL_KIN)
    assert np.linalg.eigvalsh(Mq).min() > 0
    zero = np.zeros_like(q)
    for j in range(chain.nv):
        ej = np.zeros_like(q)
        ej[:, j] = 1.0
        tau, _ = chain_inverse_dynamics(chain, q, zero, ej, np.zeros(3))
        np.testing.assert_allclose(tau, Mq[:, :, j], atol=TOL_FORCE)


def test_mass_matrix_about_origin_erratum_R4():
    """Eq. (9) corrected: M_i = [[I_O, m skew(d)], [-m skew(d), m 1]] with I_O about O_i gives
    the kinetic energy 1/2 t^T M t = 1/2 m v_C^2 + 1/2 w^T I_C w; the print's I_i about the
    CoM with the same blocks does not (the print's m d_i must be the matrix m skew(d_i))."""
    rng = np.random.default_rng(9)
    m, d = 2.0, rng.normal(size=(5, 3)) * 0.3
    B = rng.normal(size=(5, 3, 3))
    Ic = B @ np.swapaxes(B, 1, 2) + np.eye(3)
    t = rng.normal(size=(5, 6))
    vC = t[:, 3:] + np.cross(t[:, :3], d)
    T_ref = 0.5 * m * np.sum(vC**2, 1) + 0.5 * np.einsum("ni,nij,nj->n", t[:, :3], Ic, t[:, :3])
    M = denoc.mass_matrix(denoc.inertia_about_origin(Ic, m, d), m, d)
    np.testing.assert_allclose(0.5 * np.einsum("ni,nij,nj->n", t, M, t), T_ref, rtol=1e-13)
    M_bad = denoc.mass_matrix(Ic, m, d)
    assert np.abs(0.5 * np.einsum("ni,nij,nj->n", t, M_bad, t) - T_ref).min() > 1e-3


def test_twist_propagation_reading_erratum_R1():
    """Eq. (3): with a = r_Oj - r_Oi (position of O_j from O_i), A_ij t_j is the rigid-body
    velocity field v_i = v_j + w x (r_Oi - r_Oj); the other reading of a flips it."""
    rng = np.random.default_rng(11)
    ri, rj, t = rng.normal(size=(4, 3)), rng.normal(size=(4, 3)), rng.normal(size=(4, 6))
    v_ref = t[:, 3:] + np.cross(t[:, :3], ri - rj)
    got = denoc.matvec(denoc.twist_propagation(rj - ri), t)
    np.testing.assert_allclose(got[:, 3:], v_ref, atol=TOL_KIN)
    np.testing.assert_allclose(got[:, :3], t[:, :3], atol=0)
    assert np.abs(denoc.matvec(denoc.twist_propagation(ri - rj), t)[:, 3:] - v_ref).min() > 1e-3
    # wrench transfer is its transpose (eq. 24): power is the same about both points
    w = rng.normal(size=(4, 6))
    np.testing.assert_allclose(denoc.transfer_wrench(w, ri, rj),
                               np.einsum("nji,nj->ni", denoc.twist_propagation(rj - ri), w),
                               atol=TOL_KIN)


def test_euler_parameter_matrix_and_its_singularity_erratum_R3():
    """G* = (R + 1)/e0 (eq. 5) maps eps_dot to omega (parent frame, R_dot R^T), inverted by
    1/2 (e0 w + w x eps); at e0 -> 0 (a half turn) sigma_max(G*) ~ 2/e0 blows up and the
    inverse map has rank 2: the paper's 'free of singularity' holds for the 4 parameters with
    their constraint, not for eps as independent speeds."""
    rng = np.random.default_rng(12)
    eps = rng.normal(size=(6, 3))
    eps *= 0.8 / np.linalg.norm(eps, axis=1, keepdims=True)
    e = np.column_stack([np.sqrt(1 - np.sum(eps**2, 1)), eps])
    eps_dot = rng.normal(size=(6, 3))
    R = Rotation.from_quat(np.c_[e[:, 1:], e[:, 0]]).as_matrix()
    h = 1e-6
    Rs = [Rotation.from_quat(np.c_[eps + s * h * eps_dot,
                                   np.sqrt(1 - np.sum((eps + s * h * eps_dot) ** 2, 1))])
          .as_matrix() for s in (1.0, -1.0)]
    W = (Rs[0] - Rs[1]) / (2 * h) @ np.swapaxes(R, 1, 2)
    omega = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], 1)
    G = denoc.euler_parameter_matrix(R, e[:, 0])
    np.testing.assert_allclose(denoc.matvec(G, eps_dot), omega, atol=TOL_FD)
    _, back = denoc.euler_parameter_rates(e, omega)
    np.testing.assert_allclose(back, eps_dot, atol=TOL_FD)
    for e0 in (1e-2, 1e-4, 1e-6):
        ax = np.array([0.6, 0.0, 0.8])
        ee = np.r_[e0, np.sqrt(1 - e0**2) * ax]
        Rh = Rotation.from_quat(np.r_[ee[1:], ee[0]]).as_matrix()
        s = np.linalg.svd(denoc.euler_parameter_matrix(Rh[None], np.array([e0]))[0],
                          compute_uv=False)
        assert s[0] * e0 == pytest.approx(2.0, rel=1e-3)
    inv_map = np.column_stack([denoc.euler_parameter_rates(np.r_[0.0, ax][None],
                                                           np.eye(3)[c][None])[1][0]
                               for c in range(3)])
    assert np.linalg.matrix_rank(inv_map, tol=1e-12) == 2


def test_component_first_forms_equal_the_matrix_forms():
    """`denoc.*_cf` (twist pairs, samples last) = the 6 x 6 forms: ``A t_p + P theta_dot``,
    its rate with A_dot, ``A^T w`` (eq. 24) and ``M t_dot + W M E t - w^g`` with M of eq. (9)."""
    rng = np.random.default_rng(11)
    n = 40
    w_p, v_p, a, a_dot, dw, dv, al_p, acc_p, dal, dacc, d = rng.normal(size=(11, n, 3))
    cf = np.transpose
    A, A_dot = denoc.twist_propagation(a), denoc.twist_propagation_rate(a_dot)
    w, v = fast.child_twist_cf(cf(w_p), cf(v_p), cf(a), cf(dw), cf(dv))
    ref = denoc.matvec(A, np.c_[w_p, v_p]) + np.c_[dw, dv]
    np.testing.assert_allclose(np.c_[w.T, v.T], ref, atol=TOL_KIN, rtol=0)
    al, acc = fast.child_twist_rate_cf(cf(al_p), cf(acc_p), cf(w_p), cf(a), cf(a_dot), cf(dal),
                                        cf(dacc))
    ref = denoc.matvec(A, np.c_[al_p, acc_p]) + denoc.matvec(A_dot, np.c_[w_p, v_p]) + np.c_[
        dal, dacc]
    np.testing.assert_allclose(np.c_[al.T, acc.T], ref, atol=TOL_KIN, rtol=0)
    m_, f_ = fast.transfer_wrench_cf(cf(dw), cf(dv), cf(a), cf(a_dot))
    np.testing.assert_allclose(np.c_[m_.T, f_.T], denoc.transfer_wrench(np.c_[dw, dv], a, a_dot),
                               atol=TOL_KIN, rtol=0)
    B = rng.normal(size=(n, 3, 3))
    Ic = np.einsum("nij,nkj->nik", B, B) + 0.1 * np.eye(3)
    mass = 1.7
    Io = denoc.inertia_about_origin(Ic, mass, d)
    M = denoc.mass_matrix(Io, mass, d)
    t, t_dot = np.c_[w_p, v_p], np.c_[al_p, acc_p]
    n_, f_ = fast.newton_euler_cf(mass, cf(d), cf(w_p), cf(al_p), cf(acc_p),
                                   cf(denoc.matvec(Io, w_p)), cf(denoc.matvec(Io, al_p)),
                                   G[:, None])
    ref = denoc.newton_euler(M, t, t_dot) - denoc.gravity_wrench(mass, d, G)
    np.testing.assert_allclose(np.c_[n_.T, f_.T], ref, atol=TOL_FORCE, rtol=0)
