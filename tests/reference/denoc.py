"""DeNOC building blocks for open chains, samples-first: the tests' reference form.

Rahmani Hanzaki and Yoosefi, eqs. (1)-(15) (after Saha 1999), corrected where the print is
wrong (docs/errata.md). Conventions, used throughout:

* Link i carries an origin O_i on the joint that connects it to its parent. Its twist is
  ``t_i = [omega_i; v_i]`` (angular velocity [rad/s]; velocity of the body point at O_i [m/s])
  and a wrench is ``w_i = [n_i; f_i]`` (moment about O_i [N m]; force [N]), eq. (1).
* Every vector and matrix has world-frame components; every array has a leading sample axis
  N, so a twist is (N, 6), a 6 x 6 matrix (N, 6, 6), a chain's twist stack (N, 6 n).
* The joint-motion propagation of a joint is always a matrix P_i of shape (N, 6, k) with k its
  degrees of freedom (k = 1 for revolute and prismatic joints: the paper's p_i; k = 3 for a
  spherical joint in Euler parameters).

The generic serial/tree chain (`denoc_chain.OpenChain`, `chain_inverse_dynamics`) is built from
the same blocks; `rps.subsystems` uses them on the 3-RPS's three opened subsystems, which the
library's fast form (`tripteron_rps.rps.denoc`, `tripteron_rps.rps.dynamics`) is tested against.
"""

from __future__ import annotations

import numpy as np

from tripteron_rps.geometry.spatial import skew  # noqa: F401  (the reference forms use it)

E_MATRIX = np.diag([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])  # E_i of eq. (9), shape (6, 6)


def cross3(a, b):
    """Row-wise cross product of broadcastable (..., 3) arrays (np.cross without its overhead)."""
    a, b = np.broadcast_arrays(np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    out = np.empty(a.shape)
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def matvec(a, x):
    """Batched matrix-vector product ``a @ x``: (N, m, n) x (N, n) -> (N, m)."""
    return np.einsum("...ij,...j->...i", a, x)


def twist_propagation(a):
    """Twist-propagation matrix A_{i,j} of eq. (3): ``t_i = A_{i,j} t_j`` for one rigid body.

    Args:
        a: Position of O_j from O_i, ``a = r_Oj - r_Oi`` [m], shape (N, 3).

    Returns:
        ``[[1, O], [skew(a), 1]]``, shape (N, 6, 6) (the print's upper-right ``0`` is the 3 x 3
        zero matrix O: errata R1). Then ``v_i = v_j + a x omega = v_j + omega x (r_Oi - r_Oj)``.
    """
    out = np.zeros(a.shape[:-1] + (6, 6))
    out[..., :3, :3] = out[..., 3:, 3:] = np.eye(3)
    out[..., 3:, :3] = skew(a)
    return out


def twist_propagation_rate(a_dot):
    """Time derivative of `twist_propagation`: ``[[O, O], [skew(a_dot), O]]``, shape (N, 6, 6).

    Args:
        a_dot: ``v(O_j) - v(O_i)``, the rate of ``a = r_Oj - r_Oi`` [m/s], shape (N, 3).
    """
    out = np.zeros(a_dot.shape[:-1] + (6, 6))
    out[..., 3:, :3] = skew(a_dot)
    return out


def transfer_wrench(w, r_from, r_to):
    """Move a wrench's reference point: ``[n + (r_from - r_to) x f; f]`` = ``A^T w`` (eq. 24).

    Args:
        w: Wrench ``[n; f]`` about `r_from` [N m, N], shape (N, 6).
        r_from: Its reference point [m], shape (N, 3).
        r_to: The new reference point [m], shape (N, 3).

    Returns:
        The same wrench about `r_to`, shape (N, 6).
    """
    f = w[..., 3:]
    return np.concatenate([w[..., :3] + cross3(r_from - r_to, f), f], axis=-1)


def revolute_motion(u):
    """Joint-motion propagation p_i = [u_i; 0] of a revolute joint through O_i, eq. (3), (N, 6, 1).

    Args:
        u: Unit joint axis, world frame, shape (N, 3).
    """
    return np.concatenate([u, np.zeros_like(u)], axis=-1)[..., None]


def prismatic_motion(u):
    """Joint-motion propagation p_i = [0; u_i] of a prismatic joint, eq. (3), shape (N, 6, 1).

    Args:
        u: Unit joint axis (positive extending), world frame, shape (N, 3).
    """
    return np.concatenate([np.zeros_like(u), u], axis=-1)[..., None]


def euler_parameter_matrix(R_rel, e0):
    """G* = (R_rel + 1) / e0 of eq. (5): relative angular velocity ``omega = G* de/dt``.

    `omega` has the components of the parent joint frame in which R_rel is expressed, and de/dt
    is the rate of the vector part (e1, e2, e3) of the Euler parameters of R_rel, taken as
    independent (e0 = +sqrt(1 - e.e)). Singular at e0 = 0, a half turn (errata R3): there
    R_rel + 1 = 2 e e^T has rank 1, whatever the paper says about Euler parameters.

    Args:
        R_rel: Rotation from the child (link i) frame to the parent joint frame, (N, 3, 3).
        e0: Scalar Euler parameter of R_rel, shape (N,), > 0.

    Returns:
        shape (N, 3, 3).
    """
    return (R_rel + np.eye(3)) / e0[..., None, None]


def spherical_motion(R_parent, R_rel, e0):
    """Joint-motion propagation P_i = [Q G*; O] of a spherical joint centred at O_i, eqs. (4)-(5).

    Corrected (errata R3, R10): G* gives the relative angular velocity in the parent joint frame,
    so it is turned into world axes by that frame's rotation Q (the print's eq. 5 omits it,
    eq. 29 uses R21 where R21 R32 is due).

    Args:
        R_parent: Rotation of the parent joint frame into the world, shape (N, 3, 3).
        R_rel: Child frame into the parent joint frame, shape (N, 3, 3).
        e0: Scalar Euler parameter of R_rel, shape (N,).

    Returns:
        shape (N, 6, 3).
    """
    out = np.zeros(R_rel.shape[:-2] + (6, 3))
    out[..., :3, :] = R_parent @ euler_parameter_matrix(R_rel, e0)
    return out


def euler_parameter_rates(e, omega_rel):
    """Rates of the vector part of unit Euler parameters from a relative angular velocity.

    ``de/dt = 1/2 (0, omega) * e`` (quaternion product, omega in the parent frame), whose
    vector part is ``1/2 (e0 omega + omega x eps)`` and which inverts eq. (5)'s G*.

    Args:
        e: Unit Euler parameters (e0, e1, e2, e3) of R_rel, shape (N, 4).
        omega_rel: Relative angular velocity, parent-frame components [rad/s], shape (N, 3).

    Returns:
        ``(e0_dot (N,), eps_dot (N, 3))`` [1/s].
    """
    eps = e[..., 1:]
    e0_dot = -0.5 * np.einsum("...i,...i->...", omega_rel, eps)
    eps_dot = 0.5 * (e[..., :1] * omega_rel + cross3(omega_rel, eps))
    return e0_dot, eps_dot


def euler_parameter_accels(e, e0_dot, eps_dot, omega_rel, omega_rel_dot):
    """Second rates of the vector part of the Euler parameters.

    ``d2e/dt2 = 1/2 ((0, omega_dot) * e + (0, omega) * de/dt)``, vector part.

    Args:
        e: Unit Euler parameters, shape (N, 4).
        e0_dot, eps_dot: Their rates, shapes (N,), (N, 3).
        omega_rel: Relative angular velocity, parent-frame components [rad/s], (N, 3).
        omega_rel_dot: Time derivative of those components [rad/s^2], (N, 3).

    Returns:
        eps_ddot, shape (N, 3) [1/s^2].
    """
    return 0.5 * (e[..., :1] * omega_rel_dot + cross3(omega_rel_dot, e[..., 1:])
                  + e0_dot[..., None] * omega_rel + cross3(omega_rel, eps_dot))


def euler_parameter_matrix_rate_term(e, e0_dot, eps_dot):
    """The velocity-product term ``dG*/dt de/dt = 2 (e0_dot^2 + |eps_dot|^2) eps / e0``.

    From ``omega = 2 (e0 eps_dot - e0_dot eps + eps x eps_dot)``: its derivative is
    ``G* eps_ddot + 2 (e0_dot^2 + eps_dot.eps_dot) eps / e0`` (parent-frame components).

    Returns:
        shape (N, 3) [rad/s^2].
    """
    s = e0_dot**2 + np.einsum("...i,...i->...", eps_dot, eps_dot)
    return 2.0 * (s / e[..., 0])[..., None] * e[..., 1:]


def inertia_about_origin(inertia_com, mass, d):
    """Parallel-axis theorem: ``I_O = I_C + m (|d|^2 1 - d d^T)``, shape (N, 3, 3).

    Args:
        inertia_com: Inertia about the CoM, world axes [kg m^2], shape (N, 3, 3).
        mass: [kg], scalar or shape (N,).
        d: From O_i to the CoM C_i [m], shape (N, 3).
    """
    m = np.asarray(mass, dtype=float)[..., None, None]
    dd = np.einsum("...i,...i->...", d, d)[..., None, None]
    return inertia_com + m * (dd * np.eye(3) - d[..., :, None] * d[..., None, :])


def mass_matrix(inertia_o, mass, d):
    """Generalized 6 x 6 mass matrix M_i about O_i, eq. (9) corrected (errata R4).

    ``M_i = [[I_O, m skew(d)], [-m skew(d), m 1]]``: the print's off-diagonal ``m_i d_i`` are
    cross-product matrices, and I_i is about O_i (not the CoM).

    Args:
        inertia_o: Inertia about O_i, world axes [kg m^2], shape (N, 3, 3).
        mass: [kg], scalar or (N,).
        d: From O_i to the CoM [m], shape (N, 3).

    Returns:
        shape (N, 6, 6).
    """
    m = np.asarray(mass, dtype=float)[..., None, None]
    md = m * skew(d)
    out = np.empty(inertia_o.shape[:-2] + (6, 6))
    out[..., :3, :3] = inertia_o
    out[..., :3, 3:] = md
    out[..., 3:, :3] = -md
    out[..., 3:, 3:] = m * np.eye(3)
    return out


def angular_velocity_matrix(omega):
    """W_i = diag(skew(omega), skew(omega)) of eq. (9), shape (N, 6, 6)."""
    out = np.zeros(omega.shape[:-1] + (6, 6))
    out[..., :3, :3] = out[..., 3:, 3:] = skew(omega)
    return out


def newton_euler(M, t, t_dot):
    """Inertia wrench ``M t_dot + W M E t`` of eq. (8) about O_i [N m, N], shape (N, 6).

    ``W y`` is evaluated as ``[omega x y_top; omega x y_bottom]`` and ``M E t`` as
    ``M[:, :3] omega`` (E keeps the angular part), without forming W or E.

    Args:
        M: Mass matrix about O_i (`mass_matrix`), shape (N, 6, 6).
        t: Twist [omega; v(O_i)], shape (N, 6).
        t_dot: Its time derivative [alpha; a(O_i)], shape (N, 6).
    """
    w = t[..., :3]
    met = matvec(M[..., :, :3], w)
    wmet = np.concatenate([cross3(w, met[..., :3]), cross3(w, met[..., 3:])], axis=-1)
    return matvec(M, t_dot) + wmet


def gravity_wrench(mass, d, g):
    """External wrench of the weight about O_i: ``[d x m g; m g]`` (eqs. 22-23 with gravity).

    Args:
        mass: [kg], scalar or (N,).
        d: From O_i to the CoM [m], shape (N, 3).
        g: Gravitational acceleration vector [m/s^2], shape (3,) or (N, 3).
    """
    f = np.asarray(mass, dtype=float)[..., None] * np.broadcast_to(g, d.shape)
    return np.concatenate([cross3(d, f), f], axis=-1)


def n_lower(parent, origins):
    """The 6n x 6n block lower-triangular N_l of eq. (7), for a chain or a tree.

    Block (i, j) is A_{i,j} (`twist_propagation` of r_Oj - r_Oi) when link j is link i or one of
    its ancestors, else O.

    Args:
        parent: Parent index of each link (-1 for the fixed base), parents before children.
        origins: r_Oi [m], shape (N, n, 3).

    Returns:
        shape (N, 6 n, 6 n).
    """
    n = len(parent)
    out = np.zeros(origins.shape[:-2] + (6 * n, 6 * n))
    for i in range(n):
        j = i
        while j >= 0:
            out[..., 6 * i:6 * i + 6, 6 * j:6 * j + 6] = twist_propagation(
                origins[..., j, :] - origins[..., i, :])
            j = parent[j]
    return out


def n_diag(motions):
    """The 6n x (r + 3s) block-diagonal N_d of eq. (7) from the links' P_i (N, 6, k_i)."""
    n = len(motions)
    dof = sum(p.shape[-1] for p in motions)
    out = np.zeros(motions[0].shape[:-2] + (6 * n, dof))
    col = 0
    for i, p in enumerate(motions):
        out[..., 6 * i:6 * i + 6, col:col + p.shape[-1]] = p
        col += p.shape[-1]
    return out


def n_matrix(parent, origins, motions):
    """N = N_l N_d of eq. (6), assembled block by block: block (i, j) is A_{i,j} P_j.

    Equals ``n_lower(parent, origins) @ n_diag(motions)`` without the 6n x 6n product:
    ``A_{i,j} P_j = [P_omega; P_v + a x P_omega]`` with a = r_Oj - r_Oi.

    Returns:
        shape (N, 6 n, r + 3 s).
    """
    n = len(parent)
    cols = np.cumsum([0] + [p.shape[-1] for p in motions])
    out = np.zeros(origins.shape[:-2] + (6 * n, cols[-1]))
    for i in range(n):
        j = i
        while j >= 0:
            P = motions[j]
            a = origins[..., j, :] - origins[..., i, :]
            blk = out[..., 6 * i:6 * i + 6, cols[j]:cols[j + 1]]
            blk[..., :3, :] = P[..., :3, :]
            blk[..., 3:, :] = P[..., 3:, :] + np.swapaxes(
                cross3(a[..., None, :], np.swapaxes(P[..., :3, :], -1, -2)), -1, -2)
            j = parent[j]
    return out


def twists(parent, origins, motions, speeds):
    """Link twists by the recursion ``t_i = A_{i,p} t_p + P_i theta_dot_i``, eqs. (2), (4).

    Equals ``N theta_dot`` with N = N_l N_d (eq. 6); the base is fixed.

    Args:
        parent: Parent index of each link (-1: the base).
        origins: r_Oi [m], shape (N, n, 3).
        motions: P_i per link, each (N, 6, k_i).
        speeds: theta_dot_i per link, each (N, k_i).

    Returns:
        shape (N, n, 6).
    """
    out = np.zeros(origins.shape[:-1] + (6,))
    for i, j in enumerate(parent):
        t = matvec(motions[i], speeds[i])
        if j >= 0:  # A_{i,j} t_j = [omega_j; v_j + a x omega_j]
            a = origins[..., j, :] - origins[..., i, :]
            tj = out[..., j, :]
            t = t + np.concatenate([tj[..., :3], tj[..., 3:] + cross3(a, tj[..., :3])], axis=-1)
        out[..., i, :] = t
    return out


def twist_rates(parent, origins, tw, motions, accels, motion_rates):
    """Time derivatives of the twists, ``d/dt (N theta_dot) = N theta_ddot + N_dot theta_dot``.

    By the recursion ``t_dot_i = A t_dot_p + A_dot t_p + P_i theta_ddot_i + P_dot_i theta_dot_i``.

    Args:
        parent, origins, motions: As for `twists`.
        tw: The twists from `twists`, shape (N, n, 6).
        accels: theta_ddot_i per link, each (N, k_i).
        motion_rates: ``P_dot_i theta_dot_i`` per link, each (N, 6) (`revolute_motion_rate` etc.).

    Returns:
        shape (N, n, 6).
    """
    out = np.zeros_like(tw)
    for i, j in enumerate(parent):
        td = matvec(motions[i], accels[i]) + motion_rates[i]
        if j >= 0:  # A t_dot_j + A_dot t_j = [alpha_j; a_j + a x alpha_j + a_dot x omega_j]
            a = origins[..., j, :] - origins[..., i, :]
            a_dot = tw[..., j, 3:] - tw[..., i, 3:]
            tdj = out[..., j, :]
            td = td + np.concatenate([tdj[..., :3], tdj[..., 3:] + cross3(a, tdj[..., :3])
                                      + cross3(a_dot, tw[..., j, :3])], axis=-1)
        out[..., i, :] = td
    return out


def axis_motion_rate(omega_parent, u, speed, prismatic):
    """``P_dot theta_dot`` of a revolute or prismatic joint whose axis u is fixed in the parent.

    ``u_dot = omega_parent x u``; revolute: ``[u_dot; 0] theta_dot``, prismatic:
    ``[0; u_dot] d_dot``.

    Args:
        omega_parent: Angular velocity of the parent link [rad/s], shape (N, 3).
        u: Joint axis, shape (N, 3).
        speed: Joint rate, shape (N,).
        prismatic: True for a prismatic joint.
    """
    r = cross3(omega_parent, u) * speed[..., None]
    z = np.zeros_like(r)
    return np.concatenate([z, r] if prismatic else [r, z], axis=-1)


def spherical_motion_rate(R_parent, omega_parent, omega_rel_parent, rate_term):
    """``P_dot theta_dot`` of a spherical joint in Euler parameters (`spherical_motion`).

    ``d/dt (Q G* eps_dot) = Q G* eps_ddot + [omega_parent x (Q omega_rel) + Q dG*/dt eps_dot]``;
    this returns the bracket, as ``[that; 0]``.

    Args:
        R_parent: Q, parent joint frame into world, (N, 3, 3).
        omega_parent: Parent link angular velocity, world [rad/s], (N, 3).
        omega_rel_parent: Relative angular velocity, parent-frame components, (N, 3).
        rate_term: `euler_parameter_matrix_rate_term`, (N, 3).
    """
    r = cross3(omega_parent, matvec(R_parent, omega_rel_parent)) + matvec(R_parent, rate_term)
    return np.concatenate([r, np.zeros_like(r)], axis=-1)
