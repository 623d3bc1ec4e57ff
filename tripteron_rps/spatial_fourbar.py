"""Exact kinematics and virtual work of the project's one-dof spatial four-bars, as jets.

The test mechanisms ``models/rsur_spatial`` (RSUR) and ``models/rssr_spatial`` (RSSR with the
coupler's spin locked) share their crank-rocker loop: crank about world z through the origin,
ball centre A at ``crank_radius`` on the crank's x axis, rocker about world y through B0, its
tip B at ``-rocker_length`` on the rocker's z axis, ``|AB| = coupler_length``. Every position
X of the loop is a function of the crank angle th; a *jet* is the triple (X, X', X'') of it
and its first two th-derivatives, arrays sample-major ((N,) or (N, 3)). Time derivatives follow
from the chain rule. The equation numbers (S1)-(S8) are those of models/rsur_spatial/README.md;
each mechanism's module adds its coupler orientation (S4) and its Newton-Euler equations.
"""

from __future__ import annotations

import numpy as np

Z_AXIS = np.array([0.0, 0.0, 1.0])  # crank pivot axis (world)
Y_AXIS = np.array([0.0, 1.0, 0.0])  # rocker pivot axis (world)
LINKS = ("crank", "coupler", "rocker")


def dot(a, b):
    """Row-wise dot product of (N, 3) arrays, (N,)."""
    return np.einsum("ni,ni->n", a, b)


def constant_jet(v, n):
    """Jet of a constant vector v (3,) over n samples."""
    v = np.broadcast_to(np.asarray(v, dtype=float), (n, 3))
    return v, np.zeros((n, 3)), np.zeros((n, 3))


def cross_jet(a, b):
    """Jet of a x b (Leibniz rule)."""
    return (np.cross(a[0], b[0]),
            np.cross(a[1], b[0]) + np.cross(a[0], b[1]),
            np.cross(a[2], b[0]) + 2.0 * np.cross(a[1], b[1]) + np.cross(a[0], b[2]))


def unit_jet(v):
    """Jet of v / |v|: eq. (S4)."""
    s = np.linalg.norm(v[0], axis=1)
    n = v[0] / s[:, None]
    s1 = dot(n, v[1])
    n1 = (v[1] - n * s1[:, None]) / s[:, None]
    s2 = dot(n1, v[1]) + dot(n, v[2])
    n2 = (v[2] - 2.0 * n1 * s1[:, None] - n * s2[:, None]) / s[:, None]
    return n, n1, n2


def axis_rotation_jet(axis, x, x1, x2, vector):
    """Jet of R(axis, x) vector for a rotation about a fixed world axis by x(th): eq. (S6)."""
    c, s = np.cos(x)[:, None], np.sin(x)[:, None]
    k = np.broadcast_to(axis, (x.size, 3))
    v = np.broadcast_to(vector, (x.size, 3))
    r = v * c + np.cross(k, v) * s + k * dot(k, v)[:, None] * (1.0 - c)  # Rodrigues
    kr = np.cross(k, r)
    kkr = np.cross(k, kr)
    return r, kr * x1[:, None], kkr * (x1 ** 2)[:, None] + kr * x2[:, None]


def rocker_pivot(P: dict) -> np.ndarray:
    """B0 [m], (3,)."""
    return np.array([P["rocker_pivot_x"], P["rocker_pivot_y"], P["rocker_pivot_z"]])


def loop_jets(P: dict, th: np.ndarray, branch: float) -> dict:
    """Ball centre A, rocker tip B and rocker angle phi as jets in th: eq. (S1)-(S3).

    Args:
        P: the mechanism's xacro properties (lengths [m]).
        th: crank angle [rad], (N,).
        branch: sigma of eq. (S2), +1 or -1: which of the two assemblies.

    Returns:
        ``A``, ``B`` (jets of (N, 3) [m, m/rad, m/rad^2]), ``phi`` (jet of (N,) [rad]),
        ``e``: the unit coupler line A -> B (jet), ``cos_arg`` (N,) of eq. (S2).

    Raises:
        ValueError: a sample where the loop cannot be assembled (|cos| > 1 in eq. (S2)).
    """
    th = np.asarray(th, dtype=float)
    one, zero = np.ones_like(th), np.zeros_like(th)
    r1, L, r3 = P["crank_radius"], P["coupler_length"], P["rocker_length"]
    B0 = rocker_pivot(P)
    A = axis_rotation_jet(Z_AXIS, th, one, zero, np.array([r1, 0.0, 0.0]))    # eq. (S1)
    d = B0 - A[0]
    rhs = (dot(d, d) + r3 * r3 - L * L) / (2.0 * r3)                          # eq. (S2)
    cos_arg = rhs / np.hypot(d[:, 0], d[:, 2])
    if np.any(np.abs(cos_arg) > 1.0):
        k = int(np.argmax(np.abs(cos_arg) > 1.0))
        raise ValueError(f"the four-bar cannot be assembled at crank angle {th[k]:.6g} rad")
    phi = np.arctan2(d[:, 0], d[:, 2]) + branch * np.arccos(cos_arg)          # eq. (S2)
    tip = np.array([0.0, 0.0, -r3])
    Bp, B_phi, B_phiphi = axis_rotation_jet(Y_AXIS, phi, one, zero, tip)     # d/dphi, (S6)
    Bp = Bp + B0
    delta = Bp - A[0]
    g_phi = dot(delta, B_phi)
    phi1 = dot(delta, A[1]) / g_phi                                           # eq. (S3)
    delta1 = B_phi * phi1[:, None] - A[1]
    phi2 = (dot(delta, A[2]) - dot(delta, B_phiphi) * phi1 ** 2
            - dot(delta1, delta1)) / g_phi                                    # eq. (S3)
    B = (Bp, B_phi * phi1[:, None],
         B_phiphi * (phi1 ** 2)[:, None] + B_phi * phi2[:, None])             # eq. (S3)
    e = unit_jet(tuple(b - a for b, a in zip(B, A, strict=True)))            # eq. (S4)
    return {"A": A, "B": B, "phi": (phi, phi1, phi2), "e": e, "cos_arg": cos_arg}


def inertia(P: dict, link: str) -> np.ndarray:
    """Inertia tensor about the CoM in the link frame [kg m^2], (3, 3)."""
    i = {k: P[f"{link}_i{k}"] for k in ("xx", "yy", "zz", "xy", "xz", "yz")}
    return np.array([[i["xx"], i["xy"], i["xz"]],
                     [i["xy"], i["yy"], i["yz"]],
                     [i["xz"], i["yz"], i["zz"]]])


def link_states(P: dict, jets: dict, coupler_axes, th, thd, thdd) -> dict:
    """Rotations, CoM motion and angular motion of the crank, coupler and rocker.

    Args:
        P: the mechanism's xacro properties.
        jets: loop_jets() at ``th``.
        coupler_axes: the coupler frame's three column jets (the mechanism's eq. (S4)).
        th, thd, thdd: crank angle [rad], rate [rad/s], acceleration [rad/s^2], each (N,).

    Returns:
        ``{link: {"R" (N, 3, 3) link-to-world rotation; "p", "v", "a" (N, 3) [m, m/s, m/s^2]
        of the CoM; "p1" (N, 3) [m/rad]; "w1" (N, 3) [1] angular velocity per unit crank
        rate; "omega", "alpha" (N, 3) [rad/s, rad/s^2]; "I" (N, 3, 3) [kg m^2] world-frame
        inertia about the CoM; "m" [kg]}}``.
    """
    th, thd, thdd = (np.asarray(x, dtype=float) for x in (th, thd, thdd))
    n, one, zero = th.size, np.ones_like(th), np.zeros_like(th)
    frames = {                                          # (origin jet, three column jets)
        "crank": (constant_jet(np.zeros(3), n),
                  [axis_rotation_jet(Z_AXIS, th, one, zero, c) for c in np.eye(3)]),
        "coupler": (jets["A"], list(coupler_axes)),
        "rocker": (constant_jet(rocker_pivot(P), n),
                   [axis_rotation_jet(Y_AXIS, *jets["phi"], c) for c in np.eye(3)]),
    }
    out = {}
    for link in LINKS:
        origin, cols = frames[link]
        s = [P[f"{link}_com_{k}"] for k in "xyz"]
        p = [origin[k] + sum(s[j] * cols[j][k] for j in range(3)) for k in range(3)]  # (S5)
        w1 = 0.5 * sum(np.cross(c[0], c[1]) for c in cols)                       # eq. (S5)
        w2 = 0.5 * sum(np.cross(c[0], c[2]) for c in cols)                       # eq. (S5)
        R = np.stack([c[0] for c in cols], axis=2)
        out[link] = {
            "R": R, "p": p[0], "p1": p[1], "w1": w1,
            "v": p[1] * thd[:, None],
            "a": p[1] * thdd[:, None] + p[2] * (thd ** 2)[:, None],               # eq. (S7)
            "omega": w1 * thd[:, None],
            "alpha": w1 * thdd[:, None] + w2 * (thd ** 2)[:, None],               # eq. (S7)
            "I": R @ inertia(P, link) @ np.swapaxes(R, 1, 2),
            "m": P[f"{link}_mass"],
        }
    return out


def euler(s: dict) -> np.ndarray:
    """I alpha + omega x I omega [N m], (N, 3), of one link state."""
    i_omega = np.einsum("nij,nj->ni", s["I"], s["omega"])
    return np.einsum("nij,nj->ni", s["I"], s["alpha"]) + np.cross(s["omega"], i_omega)


def moment_about(s: dict, point, gravity) -> np.ndarray:
    """Rate of angular momentum about a fixed `point` minus gravity's moment [N m], (N, 3)."""
    return euler(s) + np.cross(s["p"] - point, s["m"] * (s["a"] - gravity))


def torque_virtual_work(states: dict, gravity) -> np.ndarray:
    """Crank torque [N m], (N,), by virtual work: eq. (S8)."""
    g = np.asarray(gravity, dtype=float)
    return sum(s["m"] * dot(s["a"] - g, s["p1"]) + dot(euler(s), s["w1"])
               for link, s in states.items() if link in LINKS)


def coupler_rocker_forces(P: dict, states: dict, gravity, column, rocker_coef) -> dict:
    """Newton-Euler of the coupler and the rocker with one scalar unknown mu beside the force.

    Unknowns: the force f [N] of the coupler on the rocker at B and a scalar mu whose moment
    on the coupler about A is ``column * mu`` (a universal joint's moment, or a lock's torque).
    Rows: the coupler's moments about A (3) and the rocker's about its pivot axis y (1), where
    mu enters with `rocker_coef`. Then the crank pin, rocker pivot and crank pivot forces.

    Args:
        P: the parameters; states: `link_states` plus ``"loop"``; gravity: (3,) [m/s^2].
        column: (N, 3) the direction of mu in the coupler's moment rows.
        rocker_coef: (N,) or scalar: mu's coefficient in the rocker's row.

    Returns:
        ``f``, ``mu`` (N,), ``f_a`` (crank on coupler at A), ``f_d`` (base on rocker at B0),
        ``m_d`` (base on rocker about B0, without mu's share), ``f_o`` and ``m_o`` (base on crank
        about O, without mu's share), ``w`` (B - B0) [SI].
    """
    g = np.asarray(gravity, dtype=float)
    cr, co, ro, jets = states["crank"], states["coupler"], states["rocker"], states["loop"]
    A, B = jets["A"][0], jets["B"][0]
    B0 = rocker_pivot(P)
    m2a, m3b0 = moment_about(co, A, g), moment_about(ro, B0, g)
    delta, w = B - A, B - B0
    M = np.zeros((A.shape[0], 4, 4))
    M[:, 0, 1], M[:, 0, 2], M[:, 1, 2] = -delta[:, 2], delta[:, 1], -delta[:, 0]  # [delta]x
    M[:, 1, 0], M[:, 2, 0], M[:, 2, 1] = delta[:, 2], -delta[:, 1], delta[:, 0]
    M[:, :3, 3] = column
    M[:, 3, :3] = np.cross(Y_AXIS, w)
    M[:, 3, 3] = rocker_coef
    rhs = np.concatenate([-m2a, (m3b0 @ Y_AXIS)[:, None]], axis=1)
    x = np.linalg.solve(M, rhs[:, :, None])[:, :, 0]
    f, mu = x[:, :3], x[:, 3]
    f_a = co["m"] * (co["a"] - g) + f
    f_o = cr["m"] * (cr["a"] - g) + f_a
    return {"f": f, "mu": mu, "f_a": f_a, "f_d": ro["m"] * (ro["a"] - g) - f,
            "m_d": m3b0 - np.cross(w, f), "f_o": f_o,
            "m_o": moment_about(cr, np.zeros(3), g) + np.cross(A, f_a), "w": w}


def wrench_columns(wrenches: dict) -> dict[str, np.ndarray]:
    """``{name: (force (N, 3), moment (N, 3))}`` -> ``{name_fx: ..., name_mz: ...}`` (section 9)."""
    cols = {}
    for name, (f, m) in wrenches.items():
        cols.update({f"{name}_f{a}": f[:, k] for k, a in enumerate("xyz")})
        cols.update({f"{name}_m{a}": m[:, k] for k, a in enumerate("xyz")})
    return cols
