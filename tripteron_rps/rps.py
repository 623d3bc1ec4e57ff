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

The model's path is `solve`: forward kinematics (`rps_kinematics`) and the DeNOC dynamics of
`rps_dynamics`, component-first and block by block (for speed). `link_states` and
`subsystems` give the same quantities samples-first, subsystem by subsystem, with the
matrices N, for the tests and for reading against the paper.
"""

from __future__ import annotations

import numpy as np

from . import denoc, rps_dynamics, soa
from .columns import RPS_COLUMNS
from .denoc import cross3, matvec
from .rps_dynamics import E0_MIN
from .rps_kinematics import _blocks, _kinematics, kinematics
from .spatial import rot_to_quat

ROT_Z_PI = np.diag([-1.0, -1.0, 1.0])  # platform frame (x to B_1) -> frame #8 (x to centroid)


def _axisym_inertia(x, axial, transverse):
    """Inertia of a rod about its CoM in world axes, ``I_t (1 - x x^T) + I_a x x^T``, (N, 3, 3)."""
    xx = x[..., :, None] * x[..., None, :]
    return transverse * (np.eye(3) - xx) + axial * xx


def link_states(params, kin):
    """World-frame frames, origins and CoM offsets of every link.

    Args:
        params: `RpsParams`.
        kin: `rps_kinematics.kinematics` output.

    Returns:
        dict: ``R_lower, R_upper`` (N, 3, 3, 3) frames per leg (axis 1), ``O_upper`` (N, 3, 3),
        ``d_lower, d_upper`` (N, 3, 3) CoM offsets from the origins, ``R8`` (N, 3, 3) and
        ``d8`` (N, 3) of the platform (origin B_1).
    """
    x, u = kin["x"], np.broadcast_to(params.revolute_axes, kin["x"].shape)
    lo, up = params.lower, params.upper
    R8 = kin["R"] * np.diag(ROT_Z_PI)  # = R @ ROT_Z_PI (diagonal)
    return {
        "R_lower": np.stack([x, cross3(u, x), u], axis=-1),
        "R_upper": np.stack([u, cross3(x, u), x], axis=-1),
        "O_upper": params.base_points + (kin["d"] - up.length)[..., None] * x,
        "d_lower": lo.com_distance * x, "d_upper": (up.length - up.com_distance) * x,
        "R8": R8, "d8": kin["p"] - kin["B"][:, 0],
    }


def subsystems(params, kin, links):
    """Twists, twist rates and N = N_l N_d of the opened subsystems I, II, III (eqs. 19-29).

    The reference form, subsystem by subsystem with the generic `denoc` blocks and the
    matrices N; the model's path (`rps_dynamics`) computes the same twists for all legs at once
    without N, and the tests compare the two.

    Returns:
        list of three dicts (I: leg 2, II: leg 3, III: leg 1 + platform), each with
        ``parent``, ``origins`` (N, n, 3), ``motions`` (P_i (N, 6, k_i)), ``t``, ``t_dot``
        (N, n, 6), ``N`` (N, 6 n, dof), and for III the Euler parameters ``e7`` (N, 4) of
        joint 7 (#8 relative to #3).
    """
    x, u = kin["x"], np.broadcast_to(params.revolute_axes, kin["x"].shape)
    w_leg = kin["theta_dot"][..., None] * u  # (N, 3, 3), lower and upper legs alike
    zero = np.zeros_like(kin["d"][:, 0])
    out = []
    for k in (1, 2, 0):
        origins = [np.broadcast_to(params.base_points[k], x[:, k].shape), links["O_upper"][:, k]]
        motions = [denoc.revolute_motion(u[:, k]), denoc.prismatic_motion(x[:, k])]  # eq. (21)
        speeds = [kin["theta_dot"][:, k:k + 1], kin["d_dot"][:, k:k + 1]]
        accels = [kin["theta_ddot"][:, k:k + 1], kin["d_ddot"][:, k:k + 1]]
        rates = [denoc.axis_motion_rate(np.zeros_like(u[:, k]), u[:, k], zero, False),
                 denoc.axis_motion_rate(w_leg[:, k], x[:, k], kin["d_dot"][:, k], True)]
        parent = (-1, 0)
        sub = {}
        if k == 0:  # III: joint 7 in Euler parameters, eqs. (27)-(29), errata R9, R10
            R3 = links["R_upper"][:, 0]
            R_rel = np.swapaxes(R3, -1, -2) @ links["R8"]
            e7 = rot_to_quat(R_rel)
            w_rel = matvec(np.swapaxes(R3, -1, -2), kin["omega"] - w_leg[:, 0])
            w_rel_dot = matvec(np.swapaxes(R3, -1, -2), kin["alpha"]
                               - kin["theta_ddot"][:, :1] * u[:, 0]
                               - cross3(w_leg[:, 0], kin["omega"]))
            e0_dot, eps_dot = denoc.euler_parameter_rates(e7, w_rel)
            eps_ddot = denoc.euler_parameter_accels(e7, e0_dot, eps_dot, w_rel, w_rel_dot)
            origins.append(kin["B"][:, 0])
            motions.append(denoc.spherical_motion(R3, R_rel, e7[:, 0]))
            speeds.append(eps_dot)
            accels.append(eps_ddot)
            rate_term = denoc.euler_parameter_matrix_rate_term(e7, e0_dot, eps_dot)
            rates.append(denoc.spherical_motion_rate(R3, w_leg[:, 0], w_rel, rate_term))
            parent = (-1, 0, 1)
            sub["e7"] = e7
        origins = np.stack(origins, axis=1)
        t = denoc.twists(parent, origins, motions, speeds)
        sub.update(parent=parent, origins=origins, motions=motions, t=t,
                   t_dot=denoc.twist_rates(parent, origins, t, motions, accels, rates),
                   N=denoc.n_matrix(parent, origins, motions))  # N_l N_d, eq. (21), (28)
        out.append(sub)
    return out


def inverse_dynamics(params, kin, gravity):
    """Actuator forces, cut-joint multipliers and every joint wrench (eqs. 17-34, then eq. 8).

    Block by block (`rps_kinematics.BLOCK` samples, to stay in cache) by `rps_dynamics.block`:
    twists by the recursion of eqs. (2)-(4), the links' w* (eq. 8), N^T w* and the
    multipliers' columns by the backward recursion of N^T, eq. (32) solved for the
    multipliers f85, f87 and the actuator forces, then the joint wrenches.

    Args:
        params: `RpsParams`.
        kin: `rps_kinematics.kinematics` output (samples first).
        gravity: Magnitude along -z [m/s^2].

    Returns:
        dict: ``act`` (N, 3) [N]; ``rl``, ``pu``, ``sp`` (N, 3, 6) joint wrenches per leg as
        DeNOC wrenches [moment; force] (docs/columns.md bodies, points and axes);
        ``f85``, ``f87`` (N, 3) the paper's multipliers (components in frames #5, #7).

    Raises:
        WorkspaceError: joint 7's e0 below `E0_MIN`, or eq. (32) singular (first bad block).
    """
    keys = ("d", "d_dot", "d_ddot", "theta_dot", "theta_ddot", "x", "B", "p", "omega", "alpha")
    cf = {k: soa.to_components_first(kin[k]) for k in keys}
    cf.update(t=np.asarray(kin["t"], dtype=float), R=soa.to_components_first(kin["R"], "matrix"))
    n = cf["t"].size
    out = {}
    for sl in _blocks(n):
        block = rps_dynamics.block(params, {k: v[..., sl] for k, v in cf.items()}, gravity)
        for key in ("act", "f85", "f87"):
            out.setdefault(key, np.empty((n, 3)))[sl] = block[key].T
        for key in ("rl", "pu", "sp"):
            w = out.setdefault(key, np.empty((n, 3, 6)))
            w[sl, :, :3], w[sl, :, 3:] = (soa.to_samples_first(a) for a in block[key])
    return out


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
    gravity = params.gravity if traj.gravity is None else traj.gravity
    kin = _kinematics(params, traj.t, traj.q, traj.qd, traj.qdd, lean=True)
    n = traj.t.size
    table = np.empty((len(RPS_COLUMNS), n))  # one row per column, filled block by block
    table[0], table[1:4], table[4:7], table[7:11] = traj.t, traj.q.T, kin["p"], kin["e"]
    for sl in _blocks(n):
        block = {k: v[..., sl] for k, v in kin.items()}
        block["R"] = soa.quat_to_rot(block["e"])
        dyn = rps_dynamics.block(params, block, gravity)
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
    gravity = params.gravity if traj.gravity is None else float(traj.gravity)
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


__all__ = ["E0_MIN", "ROT_Z_PI", "energy_rate", "inverse_dynamics", "link_states", "solve",
           "subsystems"]
