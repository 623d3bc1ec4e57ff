"""3-RPS inverse dynamics by DeNOC matrices with cut spherical joints (Rahmani Hanzaki, Yoosefi).

Paper numbering: leg k has revolute joint k at A_k, prismatic joint k+3 and spherical
joint k+6 at B_k; lower legs are links #2, #4, #6, upper legs #3, #5, #7, the platform #8.
Joints 8 and 9 (B_2, B_3) are cut, which leaves three open subsystems (section 4):
I = (#4, #5), II = (#6, #7), III = (#2, #3, #8). Link frames (the paper's, with this project's
inertia axes): lower leg origin A_k, axes (x_k, u_k x x_k, u_k); upper leg origin at its lower
end ``A_k + (d_k - L_upper) x_k``, axes (u_k, x_k x u_k, x_k); platform #8 origin B_1, x toward
the centroid, z the normal. Joint 7's relative orientation (#8 in #3) is in Euler parameters
with G* = (R + 1)/e0 (eq. 29). Eq. (32) is solved per sample for the actuator forces
f_p4..f_p6 and the cut-joint multipliers f85, f87 (components in frames #5, #7), then every
joint wrench follows from per-link Newton-Euler (eq. 8). Output: docs/columns.md.

`solve` is the model's path: forward kinematics (`rps.kinematics`), then the dynamics below
(`block`) on the component-first arrays of `geometry.soa`, all legs at once, block by block
(for speed), errata R6-R10. Leg k's lower link (#2, #4, #6) and upper link (#3, #5, #7) are
links 1, 2 of its subsystem (III, I, II), and the platform #8 is link 3 of III. The tests
compare these twists with the reference form (samples-first, with the matrices N) in
`tests/reference/rps.py`.

1. Twists and their rates by the recursion ``t_i = A_{i,p} t_p + P_i theta_dot_i`` (eqs. 2-4,
   19-21, 26-29; errata R3, R9, R10), joint 7 in Euler parameters (``Q G* = (R8 + R3)/e0``).
2. ``w* = M t_dot + W M E t - w^gravity`` per link (eqs. 8-9, errata R4, R7a).
3. ``N^T w*`` and ``N^T`` of the unit wrenches of the multipliers f85, f87 (eqs. 24-25, 31,
   errata R8) by the backward recursion of ``N^T = N_d^T N_l^T``: each link's wrench moved to
   its parent's origin (``A^T``, eq. 24) and added to the parent's, leaves first; joint j's
   row is ``P_j^T`` of the sum (the reference `n_matrix` gives N itself).
4. Eq. (32) ``N^T w^lambda z = N^T w*`` solved exactly by elimination in its structure: the
   actuator columns are unit vectors of the prismatic rows (errata R7b); the revolute rows of
   legs 2 and 3 pivot on f85_y, f87_y (their coefficient is -d_k, never small); the revolute row
   of leg 1 and the 3 spherical rows leave a 4 x 4 system (`soa.solve4`).
5. Joint wrenches by per-link Newton-Euler (eq. 8), from the platform down.
"""

from __future__ import annotations

import numpy as np

from ..columns import RPS_COLUMNS
from ..errors import WorkspaceError
from ..geometry import soa
from ..geometry.soa import cross, dot, matvec, matvec_t
from .closure import constants
from .continuation import _blocks
from .denoc import child_twist_cf, child_twist_rate_cf, newton_euler_cf, transfer_wrench_cf
from .kinematics import _kinematics, kinematics

E0_MIN = 1e-6  # [-] smallest admissible Euler parameter e0 of joint 7 (G* has 1/e0, errata R3)


def _rod_times(x, axial, transverse, v):
    """``(I_t (1 - x x^T) + I_a x x^T) v`` for rods along x, component-first."""
    return transverse * v + ((axial - transverse) * dot(x, v)) * x


def twists(params, kin):
    """Twists and rates of every link of the three subsystems (step 1), component-first.

    Returns:
        dict: legs (3, 3, n): ``w_leg, al_leg`` (lower and upper legs alike), ``v_upper,
        acc_upper`` (at O_upper), ``O_upper``, ``xu`` (x_k x u_k); platform (3, n) about
        B_1: ``w8, v8, al8, acc8``; joint 7: ``e7`` (4, n), ``QG`` (3, 3, n), ``R3``.
    """
    c = constants(params)
    u, A = c["u"], c["A"]
    x, d, dd, ddd = kin["x"], kin["d"], kin["d_dot"], kin["d_ddot"]
    n = d.shape[-1]
    O_u = A + (d - params.upper.length) * x
    # lower legs: t = p theta_dot (A_k fixed, u_k fixed in the base: P_dot = 0), eq. (21)
    w_l, al_l = kin["theta_dot"] * u, kin["theta_ddot"] * u
    # upper legs: prismatic joint along x_k, fixed in the lower leg (P_dot d_dot = w x x d_dot)
    a = A - O_u
    w_u, v_u = child_twist_cf(w_l, 0.0, a, 0.0, dd * x)
    al_u, acc_u = child_twist_rate_cf(al_l, 0.0, w_l, a, -v_u, 0.0, ddd * x + dd * cross(w_l, x))
    # platform #8 on upper leg 1 (#3) by joint 7, eqs. (27)-(29), errata R3, R9, R10
    xu = cross(x, u)
    R3 = np.empty((3, 3, n))
    R3[:, 0], R3[:, 1], R3[:, 2] = u[:, 0], xu[:, 0], x[:, 0]
    R8 = kin["R"].copy()
    R8[:, :2] *= -1.0  # R @ ROT_Z_PI: frame #8 has x toward the centroid
    e7 = soa.rot_to_quat(soa.matmul_t(R3, R8))  # R83, #8 in #3
    bad = e7[0] < E0_MIN
    if bad.any():
        i = int(np.argmax(bad))
        raise WorkspaceError(f"joint 7 Euler parameter e0 = {e7[0, i]:.3g}: G* = (R + 1)/e0 of "
                             "eq. (29) is singular", t=float(kin["t"][i]), limb="1")
    e0, eps = e7[0], e7[1:]
    QG = (R8 + R3) / e0  # R3 G* = R3 (R83 + 1)/e0 with R3 R83 = R8: P_7 = [R31 G*_7; O]
    w1, omega, alpha = w_l[:, 0], kin["omega"], kin["alpha"]
    w_rel = matvec_t(R3, omega - w1)  # #8 relative to #3, #3's components
    w_rel_dot = matvec_t(R3, alpha - al_l[:, 0] - cross(w1, omega))
    e0_dot = -0.5 * dot(w_rel, eps)
    eps_dot = 0.5 * (e0 * w_rel + cross(w_rel, eps))
    eps_ddot = 0.5 * (e0 * w_rel_dot + cross(w_rel_dot, eps) + e0_dot * w_rel
                      + cross(w_rel, eps_dot))
    # P_dot theta_dot: w_3 x (R3 w_rel) + R3 dG*/dt eps_dot (denoc.spherical_motion_rate)
    rate = cross(w1, matvec(R3, w_rel)) + matvec(
        R3, (2.0 * (e0_dot**2 + dot(eps_dot, eps_dot)) / e0) * eps)
    a = O_u[:, 0] - kin["B"][:, 0]
    w8, v8 = child_twist_cf(w1, v_u[:, 0], a, matvec(QG, eps_dot), 0.0)
    al8, acc8 = child_twist_rate_cf(al_l[:, 0], acc_u[:, 0], w1, a, v_u[:, 0] - v8,
                                    matvec(QG, eps_ddot) + rate, 0.0)
    return {"w_leg": w_l, "al_leg": al_l, "v_upper": v_u, "acc_upper": acc_u, "O_upper": O_u,
            "xu": xu, "w8": w8, "v8": v8, "al8": al8, "acc8": acc8, "e7": e7, "QG": QG,
            "R3": R3, "eps_dot": eps_dot, "eps_ddot": eps_ddot}


def _inertia_wrenches(params, kin, tw, gravity):
    """Step 2: (n, f) of w* about each link's origin: lower, upper (3, 3, n), platform (3, n)."""
    lo, up, m8 = params.lower, params.upper, params.platform_mass
    x, w, al = kin["x"], tw["w_leg"], tw["al_leg"]
    g = np.array([0.0, 0.0, -gravity])[:, None]
    g_leg = g[:, None]
    lower = []
    for link, dist, acc in ((lo, lo.com_distance, 0.0),
                            (up, up.length - up.com_distance, tw["acc_upper"])):
        It = link.inertia_transverse + link.mass * dist**2  # about the origin (parallel axes)
        lower.append(newton_euler_cf(link.mass, dist * x, w, al, acc,
                                     _rod_times(x, link.inertia_axial, It, w),
                                     _rod_times(x, link.inertia_axial, It, al), g_leg))
    R, d8 = kin["R"], kin["p"] - kin["B"][:, 0]
    Ic, dd8 = params.platform_inertia_com[:, None], dot(d8, d8)

    def platform_times(v):  # I_O v, I_O = R diag(Ic) R^T + m (|d|^2 1 - d d^T) about B_1
        return matvec(R, Ic * matvec_t(R, v)) + m8 * (dd8 * v - dot(d8, v) * d8)

    plat = newton_euler_cf(m8, d8, tw["w8"], tw["al8"], tw["acc8"], platform_times(tw["w8"]),
                           platform_times(tw["al8"]), g)
    return lower[0], lower[1], plat


def block(params, kin, gravity):
    """Actuator forces, multipliers and joint wrenches of one block (component-first).

    Args:
        params: `RpsParams`.
        kin: `rps.kinematics._kinematics` output for the block (samples last).
        gravity: Magnitude along -z [m/s^2].

    Returns:
        dict: ``act`` (3, n) [N]; ``f85``, ``f87`` (3, n) (frames #5, #7); per joint ``rl``,
        ``pu``, ``sp`` the pair ``(n, f)`` (3, 3, n): moment about the joint's point and force
        (docs/columns.md: A_k, the upper leg's lower end, B_k).

    Raises:
        WorkspaceError: joint 7's e0 below `E0_MIN`, or eq. (32) singular (first sample).
    """
    c = constants(params)
    u, A = c["u"], c["A"]
    x, B = kin["x"], kin["B"]
    tw = twists(params, kin)
    O_u, QG = tw["O_upper"], tw["QG"]
    (nl, fl), (nu, fu), (n8, f8) = _inertia_wrenches(params, kin, tw, gravity)
    # step 3, right side of eq. (32): N^T w*, leaves first
    b_eps = matvec_t(QG, n8)  # spherical rows, P_7 = [QG; O]
    mu, gu = transfer_wrench_cf(n8, f8, B[:, 0], O_u[:, 0])
    nu_t, fu_t = nu.copy(), fu.copy()
    nu_t[:, 0] += mu
    fu_t[:, 0] += gu
    b_d = dot(x, fu_t)  # prismatic rows, P = [0; x]
    b_th = dot(u, transfer_wrench_cf(nu_t, fu_t, O_u, A)[0] + nl)  # revolute rows, P = [u; 0]
    # step 3, columns of the multipliers: unit forces along the axes of frames #5 (leg 2) and
    # #7 (leg 3), (u, x x u, x), on the upper leg at B_k; the platform gets the opposite
    F = np.empty((3, 2, 3) + x.shape[-1:])  # (component, leg 2 | 3, axis, n)
    F[:, :, 0], F[:, :, 1], F[:, :, 2] = u[:, 1:], tw["xu"][:, 1:], x[:, 1:]
    legs = []
    for j, k in enumerate((1, 2)):  # subsystems I and II: upper leg k, then lower leg k
        Fk = F[:, j]
        m_a = transfer_wrench_cf(cross((B[:, k] - O_u[:, k])[:, None], Fk), Fk,
                                 O_u[:, k, None], A[:, k, None])[0]
        legs.append((dot(u[:, k, None], m_a), dot(x[:, k, None], Fk)))  # theta_k, d_k rows
    Fp = -F.reshape(3, 6, -1)  # on the platform at B_2 (3 axes), B_3 (3 axes), about B_1
    n_p = cross(np.repeat(B[:, 1:], 3, axis=1) - B[:, :1], Fp)
    k_eps = QG[0][:, None] * n_p[0] + QG[1][:, None] * n_p[1] + QG[2][:, None] * n_p[2]
    m3, _ = transfer_wrench_cf(n_p, Fp, B[:, :1], O_u[:, :1])
    k_d1 = dot(x[:, :1], Fp)
    k_th1 = dot(u[:, :1], transfer_wrench_cf(m3, Fp, O_u[:, :1], A[:, :1])[0])
    # step 4: eq. (32), pivots f85_y (row theta_2) and f87_y (theta_3), then a 4 x 4 system
    (k2, d2), (k3, d3) = legs
    p2, p3 = k2 / k2[1], k3 / k3[1]
    z2, z3 = b_th[1] / k2[1], b_th[2] / k3[1]
    rows = np.concatenate([k_th1[None], k_eps])  # (4, 6, n): theta_1, spherical 1..3
    M = np.empty((4, 4) + x.shape[-1:])
    M[:, 0] = rows[:, 0] - rows[:, 1] * p2[0]
    M[:, 1] = rows[:, 2] - rows[:, 1] * p2[2]
    M[:, 2] = rows[:, 3] - rows[:, 4] * p3[0]
    M[:, 3] = rows[:, 5] - rows[:, 4] * p3[2]
    rhs = np.concatenate([b_th[:1], b_eps]) - rows[:, 1] * z2 - rows[:, 4] * z3
    y, det = soa.solve4(M, rhs)
    if not np.all(np.isfinite(y)):
        i = int(np.argmax(~np.isfinite(y).all(axis=0)))
        raise WorkspaceError("singular DeNOC system (32)", t=float(kin["t"][i]))
    f85 = np.stack([y[0], z2 - p2[0] * y[0] - p2[2] * y[1], y[1]])
    f87 = np.stack([y[2], z3 - p3[0] * y[2] - p3[2] * y[3], y[3]])
    act = np.empty_like(b_d)
    act[0] = b_d[0] - dot(k_d1[:3], f85) - dot(k_d1[3:], f87)
    act[1] = b_d[1] - dot(d2, f85)
    act[2] = b_d[2] - dot(d3, f87)
    act /= dot(x, x)  # the actuator columns' prismatic entries, x_k . x_k
    # step 5: joint wrenches, ball joints (moment-free) from the platform down
    sp_f = np.empty_like(x)
    sp_f[:, 1] = -(F[:, 0, 0] * f85[0] + F[:, 0, 1] * f85[1] + F[:, 0, 2] * f85[2])
    sp_f[:, 2] = -(F[:, 1, 0] * f87[0] + F[:, 1, 1] * f87[1] + F[:, 1, 2] * f87[2])
    sp_f[:, 0] = f8 - sp_f[:, 1] - sp_f[:, 2]  # platform: w*_8 = sp_1 + sp_2 + sp_3
    pu_n = nu + cross(B - O_u, sp_f)  # upper: w* = pu - (sp moved to O_u)
    pu_f = fu + sp_f
    rl_n = nl + pu_n + cross(O_u - A, pu_f)  # lower: w* = rl - (pu moved to A_k)
    return {"act": act, "f85": f85, "f87": f87, "rl": (rl_n, fl + pu_f), "pu": (pu_n, pu_f),
            "sp": (np.zeros_like(sp_f), sp_f)}


def _axisym_inertia(x, axial, transverse):
    """Inertia of a rod about its CoM in world axes, ``I_t (1 - x x^T) + I_a x x^T``, (N, 3, 3)."""
    xx = x[..., :, None] * x[..., None, :]
    return transverse * (np.eye(3) - xx) + axial * xx


def solve(params, traj):
    """The analytical 3-RPS model: pose, actuator forces and every joint wrench per sample.

    Args:
        params: `RpsParams`.
        traj: `Trajectory` of leg lengths d1..d3 [m] with their rates.

    Returns:
        Array (N, len(RPS_COLUMNS)) in the column order of docs/columns.md
        (a column-major view: each column is contiguous).

    Raises:
        WorkspaceError: a leg outside (L_upper, L_lower + L_upper], no assembly, a singular
            pose, or joint 7's e0 below `E0_MIN` (first bad sample's time and leg).
    """
    gravity = traj.effective_gravity(params)
    kin = _kinematics(params, traj.t, traj.q, traj.qd, traj.qdd, lean=True)
    n = traj.t.size
    table = np.empty((len(RPS_COLUMNS), n))  # one row per column, filled block by block
    table[0], table[1:4], table[4:7], table[7:11] = traj.t, traj.q.T, kin["p"], kin["e"]
    for sl in _blocks(n):
        part = {k: v[..., sl] for k, v in kin.items()}
        part["R"] = soa.quat_to_rot(part["e"])
        dyn = block(params, part, gravity)
        table[11:14, sl] = dyn["act"]
        for j, joint in enumerate(("rl", "pu", "sp")):
            moment, force = dyn[joint]
            for k in range(3):  # (fx, fy, fz, mx, my, mz) per leg
                row = 14 + 18 * j + 6 * k
                table[row:row + 3, sl], table[row + 3:row + 6, sl] = force[:, k], moment[:, k]
    return table.T


def energy_rate(params, traj):
    """d/dt (T + V) of the whole 3-RPS along a trajectory [W], shape (N,).

    From the exact rates of the forward kinematics (no differencing), body by body at the
    CoM: lower leg CoM ``A_k + c_l x_k``, upper leg CoM ``B_k - c_u x_k``, both turning with
    ``theta_dot_k u_k``; the platform at its centroid. ``dT/dt = sum m v_C . a_C + w . I_C alpha``
    (world-frame I_C; ``w . (w x I_C w) = 0``), ``dV/dt = g sum m v_Cz``. The power balance
    ``sum_k act_k d_k' = d/dt (T + V)`` holds for exact actuator forces (the harness's
    ``energy`` rows; `tests/test_rps.py` checks it independently).
    """
    gravity = float(traj.effective_gravity(params))
    kin = kinematics(params, traj.t, traj.q, traj.qd, traj.qdd)
    lo, up, u = params.lower, params.upper, params.revolute_axes
    x, xd, xdd = kin["x"], kin["x_dot"], kin["x_ddot"]
    w, al = kin["theta_dot"][..., None] * u, kin["theta_ddot"][..., None] * u  # (N, 3, 3)
    g = np.array([0.0, 0.0, gravity])

    def power(m, v, a):
        return m * np.einsum("...i,...i->...", v, a + g)

    def spin(inertia, w, al):
        return np.einsum("...i,...ij,...j->...", w, inertia, al)

    rate = (power(lo.mass, lo.com_distance * xd, lo.com_distance * xdd)
            + power(up.mass, kin["B_dot"] - up.com_distance * xd,
                    kin["B_ddot"] - up.com_distance * xdd)
            + spin(_axisym_inertia(x, lo.inertia_axial, lo.inertia_transverse), w, al)
            + spin(_axisym_inertia(x, up.inertia_axial, up.inertia_transverse), w, al)).sum(1)
    R = kin["R"]
    I8 = R @ (params.platform_inertia_com[:, None] * np.swapaxes(R, -1, -2))
    return (rate + power(params.platform_mass, kin["v"], kin["a"])
            + spin(I8, kin["omega"], kin["alpha"]))
