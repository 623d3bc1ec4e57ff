"""Tripteron (3-PRRR) analytical inverse dynamics by Newton-Euler (paper 1, eqs. 48-70).

A. Arian, B. Danaei, M. Tale-Masouleh, AUT J. Model. Simul. Eng. 50(1) (2018) 61-70, section 4,
for the paper's MODIFIED, fully constrained mechanism: the z-limb EE joint is revolute about k,
the x-limb EE joint universal (first axis i fixed in the x lower link, second axis j fixed in the
EE: it transmits a moment along i x j = k only), the y-limb EE joint spherical (no moment).
Kinematics (eqs. 5-47) are in `tripteron.kinematics`; errata E1-E9 in `docs/errata.md`.

Per limb i (rail axis e_i), free bodies and the joint wrenches of docs/columns.md
(first-named body on the second, world frame, moment about the joint centre), G = a + g z_hat:

* printed by the paper (corrected): the lower-link force decomposition F_le = F^e e_i + F^a
  e_l + F^n (e_i x e_l) (eqs. 53-55), F^n from the lower link's moment about the elbow along e_i
  (eqs. 48-50, 56, 58, 59), F^a from the upper+lower links' moment about R1 along e_i (eqs. 51,
  52, 57, 60, 61; corrected: E6, E7), F^e from the EE's force balance (eqs. 62-66, corrected:
  E8) and the actuator force act_i (eqs. 67-70, written once for every limb with gravity
  m g (e_i . z_hat));
* derived here: the EE-joint moments from the EE's moment balance about r (the EE never rotates,
  so sum_i [M_le_i - c_i x F_le_i] = 0: the universal's moment along k and the revolute's two
  moments normal to k); F_ul and M_ul from the lower link's Newton and Euler equations
  (eq. (48) in full), F_pu and M_pu from the upper link's.

Every link turns about its rail axis e_i, a principal axis fixed in space, so dH/dt about the
CoM is I_rail * alpha * e_i (eq. 49): the gyroscopic term omega x (I omega) vanishes and the
link-axis and normal moments of inertia never enter. Sliders and the EE only translate, so
their inertias do not enter either.
"""

from __future__ import annotations

import numpy as np

from ..columns import TRIPTERON_COLUMNS, TRIPTERON_JOINTS
from ..errors import InputError
from .kinematics import Z_UP, cross3, dot3, ik_internal, kinematics

__all__ = ["solve", "kinematics", "joint_wrenches", "energy_rate"]

CHUNK = 4096  # [samples] per vectorised block of `solve`


def _ee_joint_moments(e, torque):
    """Split the EE's required joint moment among the EE joints (derived, not in the paper).

    Args:
        e: Rail axes of the limbs x, y, z, shape (3, 3, 1); the universal's axes are e_x (fixed
            in the x lower link) and e_y (fixed in the EE).
        torque: T = sum_i c_i x F_le_i [N m], shape (3, N): the EE's moment balance about r
            requires sum_i M_le_i = T (M_le_i the moment of lower link i on the EE).

    Returns:
        M_le [N m], shape (3, n_limbs, N): x universal: mu n with n = e_x x e_y (normal to both
        axes); y spherical: 0; z revolute about e_z: the part of T - mu n normal to e_z.
    """
    e_x, e_y, e_z = e[:, 0], e[:, 1], e[:, 2]
    n = np.cross(e_x[:, 0], e_y[:, 0])[:, None]
    mu = dot3(torque, e_z) / dot3(n, e_z)
    m_x = mu * n
    m_z = torque - m_x
    return np.stack((m_x, np.zeros_like(m_x), m_z), axis=1)


def joint_wrenches(params, k, gravity):
    """Actuator forces and every joint wrench from the kinematics (eqs. 48-70, corrected).

    Args:
        params: `TripteronParams`.
        k: Component-major kinematics from `tripteron.kinematics.ik_internal`.
        gravity: Magnitude g of the gravitational acceleration along -z [m/s^2].

    Returns:
        dict: ``act`` [N], shape (n_limbs, N); ``pu_f``, ``pu_m``, ``ul_f``, ``ul_m``, ``le_f``,
        ``le_m`` [N], [N m], shape (3, n_limbs, N), component-major, world frame, moments about
        the joint centre (R1, R2, EE joint).
    """
    up, lo = params.upper, params.lower
    e, u, l, l_hat = k["e"], k["u"], k["l"], k["l_hat"]
    i_u, i_l = up.inertia_com[1], lo.inertia_com[1]  # about the rail axis through the CoM
    g_up = gravity * Z_UP
    big_gu = k["a_u"] + g_up  # a - g_vec for the upper link CoM [m/s^2]
    big_gl = k["a_l"] + g_up
    n_l = cross3(e, l_hat)
    # eqs. (56), (58), (59): lower link's moment about the elbow along e_i.
    f_n = -lo.mass * lo.com_ratio * dot3(n_l, big_gl) - i_l * k["alpha_l"] / lo.length
    # eqs. (57), (60), (61), corrected (E6, E7): moment of both links about R1 along e_i.
    e_x_u = cross3(e, u)
    den_l = dot3(cross3(e, l), u)  # (e x l).u = l (e_l x u).e
    f_a = lo.length * (up.mass * up.com_ratio * dot3(e_x_u, big_gu)
                       + lo.mass * dot3(e_x_u, big_gl) + i_u * k["alpha_u"]
                       + dot3(u, l_hat) * f_n) / den_l
    f_perp = f_a * l_hat + f_n * n_l
    # eqs. (62)-(66), corrected (E8): EE force balance sum F_le = m_EE (a + g z_hat), solved
    # for the rail-axis components with the orthonormal rail axes.
    rhs = params.ee_mass * (k["rdd"][:, 0] + g_up[:, 0]) - f_perp.sum(axis=1)
    f_e = dot3(rhs[:, None, :], e)
    le_f = f_e * e + f_perp
    c = np.array([limb.c for limb in params.limbs], dtype=float).T[:, :, None]
    le_m = _ee_joint_moments(e, cross3(c, le_f).sum(axis=1))
    # Lower link (derived): Newton, and Euler about the elbow (eq. 48 in full).
    ul_f = le_f + lo.mass * big_gl
    ul_m = le_m + cross3(l, le_f + lo.mass * lo.com_ratio * big_gl) + i_l * k["alpha_l"] * e
    # Upper link (derived): Newton, and Euler about R1.
    pu_f = ul_f + up.mass * big_gu
    pu_m = ul_m + cross3(u, ul_f + up.mass * up.com_ratio * big_gu) + i_u * k["alpha_u"] * e
    # eqs. (67)-(70): slider's Newton equation along e_i.
    act = dot3(pu_f, e) + params.slider_mass * (k["pdd"] + gravity * dot3(e, Z_UP))
    return dict(act=act, pu_f=pu_f, pu_m=pu_m, ul_f=ul_f, ul_m=ul_m, le_f=le_f, le_m=le_m)


def solve(params, traj):
    """Tripteron inverse dynamics along a trajectory (modified mechanism, paper section 4).

    Args:
        params: `TripteronParams`.
        traj: `Trajectory` of the Tripteron: ``t`` [s] (N,), ``q`` = (X, Y, Z) [m], ``qd``,
            ``qdd`` (N, 3); gravity = ``traj.gravity`` if not None else ``params.gravity``.

    Returns:
        np.ndarray, shape (N, len(TRIPTERON_COLUMNS)), columns in `TRIPTERON_COLUMNS` order:
        t, X, Y, Z, act_{x,y,z} [N], {pu,ul,le}_{x,y,z}_{fx,fy,fz,mx,my,mz} [N, N m].

    Raises:
        InputError: not a Tripteron trajectory.
        WorkspaceError: unreachable or singular pose (first bad sample's time and limb).
    """
    if traj.mechanism != "tripteron":
        raise InputError(f"expected a tripteron trajectory, got {traj.mechanism!r}")
    gravity = float(traj.effective_gravity(params))
    t = np.asarray(traj.t, dtype=float)
    q, qd, qdd = (np.asarray(x, dtype=float) for x in (traj.q, traj.qd, traj.qdd))
    n_samples = t.shape[0]
    out = np.empty((len(TRIPTERON_COLUMNS), n_samples))  # column-major, returned transposed
    out[0] = t
    out[1:4] = q.T
    wrench_rows = out[7:].reshape(len(TRIPTERON_JOINTS), 3, 6, n_samples)  # a view: joint, limb,
    # fx fy fz mx my mz (TRIPTERON_COLUMNS order). Blocks of CHUNK samples keep the temporaries
    # in cache (1.5x faster on 1e5 samples); each block is one vectorised evaluation, checked for
    # the workspace before the next, so an error names the first bad sample overall.
    for start in range(0, n_samples, CHUNK):
        sl = slice(start, start + CHUNK)
        k = ik_internal(params, q[sl], qd[sl], qdd[sl], t[sl], full=False)
        w = joint_wrenches(params, k, gravity)
        out[4:7, sl] = w["act"]
        for j, joint in enumerate(TRIPTERON_JOINTS):
            wrench_rows[j, :, :3, sl] = np.moveaxis(w[f"{joint}_f"], 0, 1)
            wrench_rows[j, :, 3:, sl] = np.moveaxis(w[f"{joint}_m"], 0, 1)
    return out.T


def energy_rate(params, traj):
    """d/dt (T + V) of the whole mechanism along a trajectory [W], shape (N,).

    From the exact rates of the inverse kinematics (no differencing): sliders and the EE
    translate, each link turns about its rail axis (a principal axis, moment I_rail), so
    dT/dt = sum m v . a + I_rail omega alpha, and dV/dt = g sum m v_z. The power balance
    sum_i act_i p_i' = d/dt (T + V) holds for exact actuator forces (the energy check; the
    harness's ``energy`` rows).
    """
    gravity = float(traj.effective_gravity(params))
    k = kinematics(params, traj.q, traj.qd, traj.qdd)
    up, lo = params.upper, params.lower
    e_z = np.array([limb.axis[2] for limb in params.limbs])[:, None]
    dT = (params.slider_mass * k.pd * k.pdd + up.mass * (k.v_u * k.a_u).sum(-1)
          + lo.mass * (k.v_l * k.a_l).sum(-1) + up.inertia_com[1] * k.omega_u * k.alpha_u
          + lo.inertia_com[1] * k.omega_l * k.alpha_l).sum(0)
    dT += params.ee_mass * (traj.qd * traj.qdd).sum(1)
    dV = gravity * ((params.slider_mass * k.pd * e_z + up.mass * k.v_u[..., 2]
                     + lo.mass * k.v_l[..., 2]).sum(0) + params.ee_mass * traj.qd[:, 2])
    return dT + dV
