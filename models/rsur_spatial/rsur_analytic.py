"""Analytical inverse dynamics of the spatial RSUR four-bar (models/rsur_spatial).

Exact kinematics as influence coefficients: every position X(th) of the one-dof loop with its
first two derivatives X', X'' with respect to the crank angle th (a "jet" (X, X', X'')), then
velocities and accelerations by the chain rule, the crank torque by virtual work and, from
Newton-Euler of the coupler and the rocker, the ball, universal-joint and pivot wrenches. The
derivation is written out in this folder's README.md, whose equation numbers are the ones on
the implementing lines. World frame, z up; sample-major arrays: scalars (N,), vectors (N, 3).
"""

from __future__ import annotations

import pathlib

import numpy as np
import pandas as pd

from tripteron_rps.mechanism.description import effective_gravity
from tripteron_rps.xacro_properties import numeric_properties

BRANCH = -1.0    # sigma of eq. (S2): the assembly with the rocker tip below its pivot at th = 0
Z_AXIS = np.array([0.0, 0.0, 1.0])  # crank pivot axis (world)
Y_AXIS = np.array([0.0, 1.0, 0.0])  # rocker pivot axis = the universal joint's rocker axis y_B
LINKS = ("crank", "coupler", "rocker")


def parameters(folder: str | pathlib.Path) -> dict[str, float]:
    """Lengths [m], masses [kg], CoM offsets [m], inertias [kg m^2] from the folder's xacro."""
    return numeric_properties(pathlib.Path(folder) / "robot.urdf.xacro")


def _inertia(P: dict, link: str) -> np.ndarray:
    """Inertia tensor about the CoM in the link frame [kg m^2], (3, 3)."""
    i = {k: P[f"{link}_i{k}"] for k in ("xx", "yy", "zz", "xy", "xz", "yz")}
    return np.array([[i["xx"], i["xy"], i["xz"]],
                     [i["xy"], i["yy"], i["yz"]],
                     [i["xz"], i["yz"], i["zz"]]])


def _dot(a, b):
    return np.einsum("ni,ni->n", a, b)


def _cross_jet(a, b):
    """Jet of a x b (Leibniz rule)."""
    return (np.cross(a[0], b[0]),
            np.cross(a[1], b[0]) + np.cross(a[0], b[1]),
            np.cross(a[2], b[0]) + 2.0 * np.cross(a[1], b[1]) + np.cross(a[0], b[2]))


def _unit_jet(v):
    """Jet of v / |v|: eq. (S4)."""
    s = np.linalg.norm(v[0], axis=1)
    n = v[0] / s[:, None]
    s1 = _dot(n, v[1])
    n1 = (v[1] - n * s1[:, None]) / s[:, None]
    s2 = _dot(n1, v[1]) + _dot(n, v[2])
    n2 = (v[2] - 2.0 * n1 * s1[:, None] - n * s2[:, None]) / s[:, None]
    return n, n1, n2


def _axis_rotation_jet(axis, x, x1, x2, vector):
    """Jet of R(axis, x) vector for a rotation about a fixed world axis by x(th): eq. (S6)."""
    c, s = np.cos(x)[:, None], np.sin(x)[:, None]
    k = np.broadcast_to(axis, (x.size, 3))
    v = np.broadcast_to(vector, (x.size, 3))
    r = v * c + np.cross(k, v) * s + k * _dot(k, v)[:, None] * (1.0 - c)  # Rodrigues
    kr = np.cross(k, r)
    kkr = np.cross(k, kr)
    return r, kr * x1[:, None], kkr * (x1 ** 2)[:, None] + kr * x2[:, None]


def loop_jets(P: dict, th: np.ndarray) -> dict:
    """Positions of A, B, the rocker angle and the coupler axes, as jets in th.

    Args:
        P: parameters().
        th: crank angle [rad], (N,).

    Returns:
        ``A``, ``B`` (jets of (N, 3) [m, m/rad, m/rad^2]), ``phi`` (jet of (N,)),
        ``coupler_axes`` (three jets: x = e, y, z = the cross axis), ``cos_arg`` (N,) of
        eq. (S2) and ``n`` (N, 3): the universal joint's moment axis x_A x y_B.

    Raises:
        ValueError: a sample where the loop cannot be assembled (|cos| > 1 in eq. (S2)).
    """
    th = np.asarray(th, dtype=float)
    one, zero = np.ones_like(th), np.zeros_like(th)
    r1, L, r3 = P["crank_radius"], P["coupler_length"], P["rocker_length"]
    B0 = np.array([P["rocker_pivot_x"], P["rocker_pivot_y"], P["rocker_pivot_z"]])
    A = _axis_rotation_jet(Z_AXIS, th, one, zero, np.array([r1, 0.0, 0.0]))   # eq. (S1)
    d = B0 - A[0]
    rhs = (_dot(d, d) + r3 * r3 - L * L) / (2.0 * r3)                         # eq. (S2)
    cos_arg = rhs / np.hypot(d[:, 0], d[:, 2])
    if np.any(np.abs(cos_arg) > 1.0):
        k = int(np.argmax(np.abs(cos_arg) > 1.0))
        raise ValueError(f"RSUR loop cannot be assembled at crank angle {th[k]:.6g} rad")
    phi = np.arctan2(d[:, 0], d[:, 2]) + BRANCH * np.arccos(cos_arg)          # eq. (S2)
    tip = np.array([0.0, 0.0, -r3])
    Bp, B_phi, B_phiphi = _axis_rotation_jet(Y_AXIS, phi, one, zero, tip)    # d/dphi, eq. (S6)
    Bp = Bp + B0
    delta = Bp - A[0]
    g_phi = _dot(delta, B_phi)
    phi1 = _dot(delta, A[1]) / g_phi                                          # eq. (S3)
    delta1 = B_phi * phi1[:, None] - A[1]
    phi2 = (_dot(delta, A[2]) - _dot(delta, B_phiphi) * phi1 ** 2
            - _dot(delta1, delta1)) / g_phi                                   # eq. (S3)
    B = (Bp, B_phi * phi1[:, None],
         B_phiphi * (phi1 ** 2)[:, None] + B_phi * phi2[:, None])             # eq. (S3)
    e = _unit_jet(tuple(b - a for b, a in zip(B, A, strict=True)))           # eq. (S4)
    y_b = (np.broadcast_to(Y_AXIS, delta.shape), np.zeros_like(delta), np.zeros_like(delta))
    z_c = _unit_jet(_cross_jet(e, y_b))                                       # eq. (S4)
    y_c = _cross_jet(z_c, e)                                                  # eq. (S4)
    return {"A": A, "B": B, "phi": (phi, phi1, phi2), "coupler_axes": (e, y_c, z_c),
            "cos_arg": cos_arg, "n": np.cross(z_c[0], y_b[0])}


def link_states(P: dict, th, thd, thdd) -> dict:
    """Rotations, CoM motion and angular motion of the three links.

    Args:
        P: parameters().
        th, thd, thdd: crank angle [rad], rate [rad/s], acceleration [rad/s^2], each (N,).

    Returns:
        ``{link: {"R" (N, 3, 3) link-to-world rotation; "p", "v", "a" (N, 3) [m, m/s, m/s^2]
        of the CoM; "p1" (N, 3) [m/rad]; "w1" (N, 3) [1] angular velocity per unit crank
        rate; "omega", "alpha" (N, 3) [rad/s, rad/s^2]; "I" (N, 3, 3) [kg m^2] world-frame
        inertia about the CoM; "m" [kg]}}`` and ``"loop"``: loop_jets().
    """
    th, thd, thdd = (np.asarray(x, dtype=float) for x in (th, thd, thdd))
    jets = loop_jets(P, th)
    one, zero = np.ones_like(th), np.zeros_like(th)
    B0 = np.array([P["rocker_pivot_x"], P["rocker_pivot_y"], P["rocker_pivot_z"]])
    frames = {                                          # (origin jet, three column jets)
        "crank": ((0.0 * jets["A"][0],) * 3,
                  [_axis_rotation_jet(Z_AXIS, th, one, zero, c) for c in np.eye(3)]),
        "coupler": (jets["A"], list(jets["coupler_axes"])),
        "rocker": ((0.0 * jets["A"][0] + B0, 0.0 * jets["A"][0], 0.0 * jets["A"][0]),
                   [_axis_rotation_jet(Y_AXIS, *jets["phi"], c) for c in np.eye(3)]),
    }
    out = {"loop": jets}
    for link in LINKS:
        origin, cols = frames[link]
        s = [P[f"{link}_com_{k}"] for k in "xyz"]
        p = [origin[k] + sum(s[j] * cols[j][k] for j in range(3)) for k in range(3)]  # eq. (S5)
        w1 = 0.5 * sum(np.cross(c[0], c[1]) for c in cols)                       # eq. (S5)
        w2 = 0.5 * sum(np.cross(c[0], c[2]) for c in cols)                       # eq. (S5)
        R = np.stack([c[0] for c in cols], axis=2)
        out[link] = {
            "R": R, "p": p[0], "p1": p[1], "w1": w1,
            "v": p[1] * thd[:, None],
            "a": p[1] * thdd[:, None] + p[2] * (thd ** 2)[:, None],               # eq. (S7)
            "omega": w1 * thd[:, None],
            "alpha": w1 * thdd[:, None] + w2 * (thd ** 2)[:, None],               # eq. (S7)
            "I": R @ _inertia(P, link) @ np.swapaxes(R, 1, 2),
            "m": P[f"{link}_mass"],
        }
    return out


def _euler(s):
    """I alpha + omega x I omega [N m], (N, 3)."""
    i_omega = np.einsum("nij,nj->ni", s["I"], s["omega"])
    return np.einsum("nij,nj->ni", s["I"], s["alpha"]) + np.cross(s["omega"], i_omega)


def torque_virtual_work(states: dict, gravity) -> np.ndarray:
    """Crank torque [N m], (N,), by virtual work: eq. (S8)."""
    g = np.asarray(gravity, dtype=float)
    return sum(s["m"] * _dot(s["a"] - g, s["p1"]) + _dot(_euler(s), s["w1"])
               for link, s in states.items() if link in LINKS)


def newton_euler(P: dict, states: dict, gravity) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Joint and loop wrenches (force [N], moment [N m], each (N, 3), world), eq. (S9)-(S12).

    Returns:
        ``{"loop1": coupler on rocker about B, "ball": crank on coupler about A,
        "rocker_pivot": base on rocker about B0, "crank_pivot": base on crank about O}``.
    """
    g = np.asarray(gravity, dtype=float)
    cr, co, ro, jets = states["crank"], states["coupler"], states["rocker"], states["loop"]
    A, B, n = jets["A"][0], jets["B"][0], jets["n"]
    B0 = np.array([P["rocker_pivot_x"], P["rocker_pivot_y"], P["rocker_pivot_z"]])

    def moment_about(s, point):                          # I alpha + w x I w + r x m (a - g)
        return _euler(s) + np.cross(s["p"] - point, s["m"] * (s["a"] - g))

    m2a, m3b0 = moment_about(co, A), moment_about(ro, B0)
    delta, w = B - A, B - B0
    N = A.shape[0]
    M = np.zeros((N, 4, 4))                              # unknowns (f, mu): eq. (S9)
    M[:, 0, 1], M[:, 0, 2], M[:, 1, 2] = -delta[:, 2], delta[:, 1], -delta[:, 0]  # [delta]x
    M[:, 1, 0], M[:, 2, 0], M[:, 2, 1] = delta[:, 2], -delta[:, 1], delta[:, 0]
    M[:, :3, 3] = n
    M[:, 3, :3] = np.cross(Y_AXIS, w)
    M[:, 3, 3] = n @ Y_AXIS
    rhs = np.concatenate([-m2a, (m3b0 @ Y_AXIS)[:, None]], axis=1)
    x = np.linalg.solve(M, rhs[:, :, None])[:, :, 0]
    f, m = x[:, :3], x[:, 3:] * n                       # universal joint: moment along n
    f_a = co["m"] * (co["a"] - g) + f                    # eq. (S10)
    f_d = ro["m"] * (ro["a"] - g) - f                    # eq. (S11)
    m_d = m3b0 - np.cross(w, f) - m                      # eq. (S11)
    f_o = cr["m"] * (cr["a"] - g) + f_a                  # eq. (S12)
    m_o = moment_about(cr, 0.0 * A) + np.cross(A, f_a)   # eq. (S12)
    return {"loop1": (f, m), "ball": (f_a, 0.0 * f_a), "rocker_pivot": (f_d, m_d),
            "crank_pivot": (f_o, m_o)}


def solve(mechanism, trajectory) -> pd.DataFrame:
    """Section-9 analytic model: crank torque, every tree-joint wrench and the loop wrench.

    Args:
        mechanism: the Mechanism (uses ``.folder`` and ``.gravity`` [m/s^2], (3,)).
        trajectory: ``.t`` (N,) [s], ``.q``, ``.qd``, ``.qdd`` (N, 1): the crank angle [rad]
            and its rates; ``.gravity`` (optional, m/s^2): a magnitude overriding the
            mechanism's (``effective_gravity``, the engines' rule).

    Returns:
        ``t``, ``act_crank_pivot`` [N m] (virtual work, eq. (S8)), ``<joint>_{fx..mz}`` for
        crank_pivot, ball_z, ball_y, ball_x (the three hinges of the ball pass the same
        wrench: their links are massless) and rocker_pivot, ``loop1_{fx..mz}`` [N, N m].
    """
    P = parameters(mechanism.folder)
    q, qd, qdd = (np.asarray(x, dtype=float)[:, 0] for x in
                  (trajectory.q, trajectory.qd, trajectory.qdd))
    g = effective_gravity(mechanism, getattr(trajectory, "gravity", None))
    states = link_states(P, q, qd, qdd)
    ne = newton_euler(P, states, g)
    cols = {"t": np.asarray(trajectory.t, dtype=float),
            "act_crank_pivot": torque_virtual_work(states, g)}
    wrenches = {"crank_pivot": ne["crank_pivot"], "ball_z": ne["ball"], "ball_y": ne["ball"],
                "ball_x": ne["ball"], "rocker_pivot": ne["rocker_pivot"], "loop1": ne["loop1"]}
    for name, (f, m) in wrenches.items():
        for k, axis in enumerate("xyz"):
            cols[f"{name}_f{axis}"] = f[:, k]
        for k, axis in enumerate("xyz"):
            cols[f"{name}_m{axis}"] = m[:, k]
    return pd.DataFrame(cols)
