"""DeNOC inverse dynamics of any open chain (a serial chain or a tree) on a fixed base.

The chain's data (joint placements, axes, link inertias) are given once, as in a URDF; the
kinematics and the DeNOC matrices (`tripteron_rps.denoc`) are then built per sample, and the
joint forces follow from eq. (12) of Rahmani Hanzaki and Yoosefi (Saha 1999),

    tau = N^T (M t_dot + W M E t - w^e),   N = N_l N_d,

with w^e the weights. Batched over a leading sample axis N (no loop over samples).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tripteron_rps.geometry.spatial import quat_to_rot

from . import denoc
from .denoc import skew

JOINT_DOF = {"revolute": 1, "prismatic": 1, "spherical": 3}


@dataclass(frozen=True)
class OpenChain:
    """A tree of rigid links, each joined to its parent (or the base) by one joint.

    Link frame i has its origin O_i at joint i. At zero joint displacement it is the joint
    frame: placed in the parent link frame by (`placement_rot`, `placement_pos`); a revolute
    joint then turns it about `axis` by q_i, a prismatic one translates it along `axis` by q_i,
    a spherical one turns it by the unit Euler parameters (e0, eps) with eps = q_i (3 values)
    and e0 = +sqrt(1 - eps.eps).

    Attributes:
        parent: Parent link of each link, -1 for the base; parents precede children.
        joint: ``"revolute"``, ``"prismatic"`` or ``"spherical"`` per link.
        placement_rot: Joint frame in the parent link frame, shape (n, 3, 3).
        placement_pos: Joint origin in the parent link frame [m], shape (n, 3).
        axis: Unit joint axis in the joint frame, shape (n, 3) (unused for spherical joints).
        mass: Link masses [kg], shape (n,).
        com: CoM from O_i in the link frame [m], shape (n, 3).
        inertia_com: Inertia about the CoM, link-frame axes [kg m^2], shape (n, 3, 3).
    """

    parent: tuple
    joint: tuple
    placement_rot: np.ndarray
    placement_pos: np.ndarray
    axis: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    inertia_com: np.ndarray

    def __post_init__(self):
        n = len(self.parent)
        if any(p >= i for i, p in enumerate(self.parent)):
            raise ValueError("parents must precede their children")
        if len(self.joint) != n or any(j not in JOINT_DOF for j in self.joint):
            raise ValueError(f"joint types must be one of {sorted(JOINT_DOF)}")
        shapes = {"placement_rot": (n, 3, 3), "placement_pos": (n, 3), "axis": (n, 3),
                  "mass": (n,), "com": (n, 3), "inertia_com": (n, 3, 3)}
        for name, shape in shapes.items():
            if np.shape(getattr(self, name)) != shape:
                raise ValueError(f"{name} must have shape {shape}")

    @property
    def dof(self):
        """Degrees of freedom of each joint, tuple of int."""
        return tuple(JOINT_DOF[j] for j in self.joint)

    @property
    def nv(self):
        """Number of generalized speeds (r + 3 s)."""
        return sum(self.dof)


def _axis_rotation(axis, angle):
    """Rodrigues: rotation by `angle` (N,) about the unit `axis` (3,), shape (N, 3, 3)."""
    k = skew(axis)
    s, c = np.sin(angle)[..., None, None], np.cos(angle)[..., None, None]
    return np.eye(3) + s * k + (1 - c) * (k @ k)


def chain_state(chain, q, qd, qdd):
    """Kinematics and DeNOC matrices of an open chain at N samples.

    Args:
        chain: `OpenChain`.
        q, qd, qdd: Joint coordinates, speeds and accelerations, shape (N, nv) each
            (revolute [rad], prismatic [m], spherical: the vector part of the Euler parameters).

    Returns:
        dict with ``R`` (N, n, 3, 3) link frames in world, ``origins`` (N, n, 3), ``motions``
        (list of P_i (N, 6, k_i)), ``t`` and ``t_dot`` (N, n, 6) twists about O_i and their
        rates, ``com`` (N, n, 3) CoM offsets from O_i in world axes, ``N`` (N, 6n, nv).
    """
    q, qd, qdd = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (q, qd, qdd))
    n, ns = len(chain.parent), q.shape[0]
    R = np.empty((ns, n, 3, 3))
    origins = np.empty((ns, n, 3))
    motions, speeds, accels, rates = [], [], [], []
    omega = np.zeros((ns, n, 3))
    col = 0
    for i, (p, kind) in enumerate(zip(chain.parent, chain.joint, strict=True)):
        k = JOINT_DOF[kind]
        qi, qdi, qddi = q[:, col:col + k], qd[:, col:col + k], qdd[:, col:col + k]
        col += k
        R_p = np.broadcast_to(np.eye(3), (ns, 3, 3)) if p < 0 else R[:, p]
        O_p = np.zeros((ns, 3)) if p < 0 else origins[:, p]
        w_p = np.zeros((ns, 3)) if p < 0 else omega[:, p]
        Q = R_p @ chain.placement_rot[i]  # joint frame into world
        O = O_p + denoc.matvec(R_p, np.broadcast_to(chain.placement_pos[i], (ns, 3)))
        u = denoc.matvec(Q, np.broadcast_to(chain.axis[i], (ns, 3)))
        if kind == "revolute":
            R[:, i] = Q @ _axis_rotation(chain.axis[i], qi[:, 0])
            P = denoc.revolute_motion(u)
            rate = denoc.axis_motion_rate(w_p, u, qdi[:, 0], prismatic=False)
            omega[:, i] = w_p + u * qdi
        elif kind == "prismatic":
            R[:, i] = Q
            O = O + u * qi
            P = denoc.prismatic_motion(u)
            rate = denoc.axis_motion_rate(w_p, u, qdi[:, 0], prismatic=True)
            omega[:, i] = w_p
        else:  # spherical, eqs. (4)-(5) with Euler parameters
            e = np.concatenate([np.sqrt(1.0 - np.sum(qi**2, axis=1, keepdims=True)), qi], axis=1)
            R_rel = quat_to_rot(e)
            R[:, i] = Q @ R_rel
            P = denoc.spherical_motion(Q, R_rel, e[:, 0])
            e0_dot = -np.sum(qi * qdi, axis=1) / e[:, 0]
            w_rel = denoc.matvec(denoc.euler_parameter_matrix(R_rel, e[:, 0]), qdi)
            rate = denoc.spherical_motion_rate(
                Q, w_p, w_rel, denoc.euler_parameter_matrix_rate_term(e, e0_dot, qdi))
            omega[:, i] = w_p + denoc.matvec(Q, w_rel)
        origins[:, i] = O
        motions.append(P)
        speeds.append(qdi)
        accels.append(qddi)
        rates.append(rate)
    t = denoc.twists(chain.parent, origins, motions, speeds)
    t_dot = denoc.twist_rates(chain.parent, origins, t, motions, accels, rates)
    com = np.einsum("snij,nj->sni", R, chain.com)
    N = denoc.n_lower(chain.parent, origins) @ denoc.n_diag(motions)  # eqs. (6)-(7)
    return {"R": R, "origins": origins, "motions": motions, "t": t, "t_dot": t_dot,
            "com": com, "N": N}


def link_mass_matrices(chain, state):
    """M_i of eq. (9) about O_i in world axes for every link, shape (N, n, 6, 6)."""
    R = state["R"]
    inertia_com = R @ chain.inertia_com @ np.swapaxes(R, -1, -2)
    inertia_o = denoc.inertia_about_origin(inertia_com, chain.mass[None, :], state["com"])
    return denoc.mass_matrix(inertia_o, chain.mass[None, :], state["com"])


def chain_inverse_dynamics(chain, q, qd, qdd, gravity=(0.0, 0.0, -9.81)):
    """Joint forces of an open chain by DeNOC, eq. (12): ``N^T (M t_dot + W M E t - w^e)``.

    Args:
        chain: `OpenChain`.
        q, qd, qdd: shape (N, nv) each (see `chain_state`).
        gravity: Gravitational acceleration vector [m/s^2], shape (3,).

    Returns:
        Generalized forces [N m, N; spherical: per unit eps_dot], shape (N, nv), and the
        per-link wrench ``M t_dot + W M E t - w^e`` about O_i, shape (N, n, 6), which the
        joints must supply (used for the joint reactions).
    """
    state = chain_state(chain, q, qd, qdd)
    M = link_mass_matrices(chain, state)
    w_star = denoc.newton_euler(M, state["t"], state["t_dot"])
    w_star = w_star - denoc.gravity_wrench(chain.mass[None, :], state["com"], np.asarray(gravity))
    ns, n = w_star.shape[:2]
    tau = np.einsum("sij,si->sj", state["N"], w_star.reshape(ns, 6 * n))
    return tau, w_star


def chain_mass_matrix(chain, q):
    """Generalized inertia matrix ``N^T M N`` (Saha 1997), shape (N, nv, nv)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    zero = np.zeros_like(q)
    state = chain_state(chain, q, zero, zero)
    M = link_mass_matrices(chain, state)
    ns, n = M.shape[:2]
    Mbig = np.zeros((ns, 6 * n, 6 * n))
    for i in range(n):
        Mbig[:, 6 * i:6 * i + 6, 6 * i:6 * i + 6] = M[:, i]
    return np.swapaxes(state["N"], -1, -2) @ Mbig @ state["N"]
