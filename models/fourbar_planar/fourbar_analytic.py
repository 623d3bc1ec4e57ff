"""Analytical inverse dynamics of the planar crank-rocker four-bar (models/fourbar_planar).

Closed-form position analysis, velocities and accelerations by differentiating the loop
equation, the actuator torque by virtual work and, independently, by Newton-Euler of the three
links, which also gives the pin forces. The derivation is written out in this folder's
README.md; the equation numbers there are the ones on the implementing lines here.

Notation (plane x-y, angles about +z from +x, 2-vectors): ``u(x) = (cos x, sin x)``,
``n(x) = (-sin x, cos x)``; crank angle ``th`` (the actuated ``crank_pivot``), coupler angle
``be`` (absolute), rocker angle ``ph``; O = origin, A = crank pin, B = coupler-rocker pin,
D = (d, 0). ``X'`` and ``X''`` are derivatives with respect to ``th`` (influence coefficients).
Every array is sample-major: scalars (N,), plane vectors (N, 2).
"""

from __future__ import annotations

import pathlib

import numpy as np
import pandas as pd

from tripteron_rps.mechanism.description import effective_gravity
from tripteron_rps.xacro_properties import numeric_properties

BRANCH = 1.0  # sigma of eq. (2): the open assembly, pin B on the +y side of line OD at th = 0

LINKS = ("crank", "coupler", "rocker")
JOINTS = ("crank_pivot", "crank_pin", "rocker_pivot")  # parent -> child at O, A, D


def parameters(folder: str | pathlib.Path) -> dict[str, float]:
    """Lengths [m], masses [kg], CoM offsets [m], inertias [kg m^2] from the folder's xacro."""
    return numeric_properties(pathlib.Path(folder) / "robot.urdf.xacro")


def _u(x):
    return np.stack([np.cos(x), np.sin(x)], axis=-1)


def _n(x):
    return np.stack([-np.sin(x), np.cos(x)], axis=-1)


def _cross(p, q):
    """The z component of the cross product of plane vectors, shape (N,)."""
    return p[..., 0] * q[..., 1] - p[..., 1] * q[..., 0]


def angles(P: dict, th: np.ndarray) -> dict[str, np.ndarray]:
    """Link angles and their first two derivatives with respect to the crank angle.

    Args:
        P: parameters().
        th: crank angle [rad], shape (N,).

    Returns:
        ``{link: (angle, angle', angle'')}`` [rad, 1, 1/rad], each (N,), and ``"det"``: the
        determinant of eq. (4) [m^2] (zero at the four-bar's singular, folded positions).

    Raises:
        ValueError: a sample where the loop cannot be assembled (|cos| > 1 in eq. (2)).
    """
    a, b, c, d = (P[k] for k in ("crank_length", "coupler_length", "rocker_length",
                                 "ground_length"))
    th = np.asarray(th, dtype=float)
    A = a * _u(th)                                                 # eq. (1)
    r = np.array([d, 0.0]) - A
    Pc, Qc = 2.0 * c * r[:, 0], 2.0 * c * r[:, 1]                  # eq. (2)
    Rc = b * b - np.einsum("ni,ni->n", r, r) - c * c
    cos_arg = Rc / np.hypot(Pc, Qc)
    if np.any(np.abs(cos_arg) > 1.0):
        k = int(np.argmax(np.abs(cos_arg) > 1.0))
        raise ValueError(f"four-bar cannot be assembled at crank angle {th[k]:.6g} rad")
    ph = np.arctan2(Qc, Pc) + BRANCH * np.arccos(cos_arg)          # eq. (2)
    B = np.array([d, 0.0]) + c * _u(ph)
    be = np.arctan2(B[:, 1] - A[:, 1], B[:, 0] - A[:, 0])          # eq. (3)
    c1, c2 = b * _n(be), -c * _n(ph)                               # eq. (4): columns
    det = _cross(c1, c2)
    rhs1 = -a * _n(th)
    be1, ph1 = _cross(rhs1, c2) / det, _cross(c1, rhs1) / det      # eq. (4), Cramer
    rhs2 = (a * _u(th) + b * _u(be) * (be1 ** 2)[:, None]
            - c * _u(ph) * (ph1 ** 2)[:, None])                    # eq. (5)
    be2, ph2 = _cross(rhs2, c2) / det, _cross(c1, rhs2) / det      # eq. (5), Cramer
    one = np.ones_like(th)
    return {"crank": (th, one, 0.0 * one), "coupler": (be, be1, be2),
            "rocker": (ph, ph1, ph2), "det": det}


def _body_point(s, x, x1, x2):
    """R(x) s and its th-derivatives, for a point s fixed in a link at angle x (eq. 8)."""
    s_x, s_y = s
    p = s_x * _u(x) + s_y * _n(x)
    js = s_x * _n(x) - s_y * _u(x)                                  # R(x) J s, J = rot(+90 deg)
    return p, js * x1[:, None], js * x2[:, None] - p * (x1 ** 2)[:, None]


def link_states(P: dict, th, thd, thdd) -> dict[str, dict[str, np.ndarray]]:
    """Angles, rates and CoM positions, velocities, accelerations of the three links.

    Args:
        P: parameters().
        th, thd, thdd: crank angle [rad], rate [rad/s], acceleration [rad/s^2], each (N,).

    Returns:
        ``{link: {"angle", "omega", "alpha" (N,) [rad, rad/s, rad/s^2]; "p", "v", "a" (N, 2)
        [m, m/s, m/s^2] of the CoM; "p1" (N, 2) [m] its th-derivative; "w1" (N,) the angle's
        th-derivative; "origin" (N, 2) [m] the link's pivot; "tip" (N, 2) [m] its far pin;
        "m" [kg], "I" [kg m^2] about the CoM}``.
    """
    th, thd, thdd = (np.asarray(x, dtype=float) for x in (th, thd, thdd))
    ang = angles(P, th)
    a, d = P["crank_length"], P["ground_length"]
    zero = np.zeros((th.size, 2))
    A, A1, A2 = a * _u(th), a * _n(th), -a * _u(th)                 # eq. (1), (8)
    origins = {"crank": (zero, zero, zero), "coupler": (A, A1, A2),
               "rocker": (zero + np.array([d, 0.0]), zero, zero)}
    tips = {"crank": "crank_length", "coupler": "coupler_length", "rocker": "rocker_length"}
    out = {}
    for link in LINKS:
        x, x1, x2 = ang[link]
        o, o1, o2 = origins[link]
        s = (P[f"{link}_com_x"], P[f"{link}_com_y"])
        q, q1, q2 = _body_point(s, x, x1, x2)
        p, p1, p2 = o + q, o1 + q1, o2 + q2                         # eq. (7), (8)
        out[link] = {
            "angle": x, "w1": x1,
            "omega": x1 * thd, "alpha": x1 * thdd + x2 * thd ** 2,   # eq. (6)
            "p": p, "p1": p1, "v": p1 * thd[:, None],
            "a": p1 * thdd[:, None] + p2 * (thd ** 2)[:, None],     # eq. (6)
            "origin": o, "tip": o + P[tips[link]] * _u(x),
            "m": P[f"{link}_mass"], "I": P[f"{link}_izz"],
        }
    return out


def torque_virtual_work(states: dict, gravity) -> np.ndarray:
    """Crank torque [N m], (N,), by virtual work: eq. (9)."""
    g = np.asarray(gravity, dtype=float)[:2]
    tau = 0.0
    for s in states.values():
        tau = tau + (s["m"] * np.einsum("ni,ni->n", s["a"] - g, s["p1"])
                     + s["I"] * s["alpha"] * s["w1"])
    return tau


def newton_euler(states: dict, gravity) -> dict[str, np.ndarray]:
    """Pin forces [N] (N, 2) and the crank torque [N m] (N,) from Newton-Euler, eq. (10)-(13).

    Returns:
        ``{"loop": force of the coupler on the rocker at B, "crank_pin": crank on coupler at
        A, "rocker_pivot": base on rocker at D, "crank_pivot": base on crank at O, "tau":
        crank torque (the moment of the base on the crank about O)}``.
    """
    g = np.asarray(gravity, dtype=float)[:2]
    cr, co, ro = states["crank"], states["coupler"], states["rocker"]
    A, B, D = co["origin"], co["tip"], ro["origin"]

    def moment_about(s, point):                                     # I alpha + r x m (a - g)
        return s["I"] * s["alpha"] + _cross(s["p"] - point, s["m"] * (s["a"] - g))

    m2a, m3d = moment_about(co, A), moment_about(ro, D)
    u, w = B - A, B - D
    det = _cross(u, w)                                              # eq. (10): -u x L = m2a,
    lx = (-m2a * w[:, 0] - m3d * u[:, 0]) / det                     #           w x L = m3d
    ly = (-m2a * w[:, 1] - m3d * u[:, 1]) / det
    loop = np.stack([lx, ly], axis=1)
    f_a = co["m"] * (co["a"] - g) + loop                            # eq. (11)
    f_d = ro["m"] * (ro["a"] - g) - loop                            # eq. (12)
    f_o = cr["m"] * (cr["a"] - g) + f_a                             # eq. (13)
    tau = moment_about(cr, 0.0 * A) + _cross(A, f_a)                # eq. (13)
    return {"loop": loop, "crank_pin": f_a, "rocker_pivot": f_d, "crank_pivot": f_o,
            "tau": tau}


def solve(mechanism, trajectory) -> pd.DataFrame:
    """Section-9 analytic model: actuator torque, tree-joint and loop wrenches in the plane.

    Args:
        mechanism: the Mechanism (uses ``.folder`` and ``.gravity`` [m/s^2], (3,)).
        trajectory: ``.t`` (N,) [s], ``.q``, ``.qd``, ``.qdd`` (N, 1): the crank angle [rad]
            and its rates; ``.gravity`` (optional, m/s^2): a magnitude overriding the
            mechanism's (``effective_gravity``, the engines' rule).

    Returns:
        ``t``, ``act_crank_pivot`` [N m], ``<joint>_{fx,fy,mz}`` for the three moving joints
        and ``loop1_{fx,fy,mz}`` [N, N m] (world frame, about the joint origin / about B).
        The out-of-plane components (fz, mx, my) are left out: the revolute closure's
        out-of-plane rows are redundant with the planar tree, so they are not unique.
    """
    P = parameters(mechanism.folder)
    q, qd, qdd = (np.asarray(x, dtype=float)[:, 0] for x in
                  (trajectory.q, trajectory.qd, trajectory.qdd))
    g = effective_gravity(mechanism, getattr(trajectory, "gravity", None))
    states = link_states(P, q, qd, qdd)
    ne = newton_euler(states, g)
    zero = np.zeros_like(q)
    cols = {"t": np.asarray(trajectory.t, dtype=float),
            "act_crank_pivot": torque_virtual_work(states, g)}
    moments = {"crank_pivot": cols["act_crank_pivot"], "crank_pin": zero,
               "rocker_pivot": zero, "loop1": zero}
    for name in (*JOINTS, "loop1"):
        force = ne["loop" if name == "loop1" else name]
        cols[f"{name}_fx"], cols[f"{name}_fy"] = force[:, 0], force[:, 1]
        cols[f"{name}_mz"] = moments[name]
    return pd.DataFrame(cols)
