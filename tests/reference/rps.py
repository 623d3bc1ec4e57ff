"""3-RPS inverse dynamics by DeNOC matrices, reference form (numbering and frames: the
library's `tripteron_rps.rps.dynamics` docstring).

The reference form of the 3-RPS dynamics, for the tests only: `link_states` and `subsystems` give
samples-first, subsystem by subsystem, with the matrices N, the quantities that the library's
fast form (`tripteron_rps.rps.dynamics`) computes all legs at once; `inverse_dynamics` returns
the per-leg wrenches as DeNOC wrenches and the paper's multipliers f85, f87.
"""

from __future__ import annotations

import numpy as np

from tripteron_rps.geometry import soa
from tripteron_rps.geometry.spatial import rot_to_quat
from tripteron_rps.rps import dynamics as rps_dynamics
from tripteron_rps.rps.continuation import _blocks

from . import denoc
from .denoc import cross3, matvec

ROT_Z_PI = np.diag([-1.0, -1.0, 1.0])  # platform frame (x to B_1) -> frame #8 (x to centroid)


def link_states(params, kin):
    """World-frame frames, origins and CoM offsets of every link.

    Args:
        params: `RpsParams`.
        kin: `rps.kinematics.kinematics` output.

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
    matrices N; the model's path (`rps.dynamics`) computes the same twists for all legs at once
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

    Block by block (`rps.kinematics.BLOCK` samples, to stay in cache) by `rps.dynamics.block`:
    twists by the recursion of eqs. (2)-(4), the links' w* (eq. 8), N^T w* and the
    multipliers' columns by the backward recursion of N^T, eq. (32) solved for the
    multipliers f85, f87 and the actuator forces, then the joint wrenches.

    Args:
        params: `RpsParams`.
        kin: `rps.kinematics.kinematics` output (samples first).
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


__all__ = ["ROT_Z_PI", "inverse_dynamics", "link_states", "subsystems"]
