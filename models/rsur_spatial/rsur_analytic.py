"""Analytical inverse dynamics of the spatial RSUR four-bar (models/rsur_spatial).

Exact kinematics as influence coefficients: every position X(th) of the one-dof loop with its
first two derivatives X', X'' with respect to the crank angle th (a "jet", the shared
crank-rocker loop of ``tripteron_rps.spatial_fourbar``), velocities and accelerations by the
chain rule, the crank torque by virtual work and, from Newton-Euler of the coupler and the
rocker, the ball, universal-joint and pivot wrenches. The derivation is written out in this
folder's README.md, whose equation numbers are the ones on the implementing lines. World
frame, z up; sample-major arrays: scalars (N,), vectors (N, 3).
"""

from __future__ import annotations

import pathlib

import numpy as np
import pandas as pd

from tripteron_rps import spatial_fourbar as sf
from tripteron_rps.mechanism.description import effective_gravity
from tripteron_rps.xacro_properties import numeric_properties

BRANCH = -1.0    # sigma of eq. (S2): the assembly with the rocker tip below its pivot at th = 0
LINKS = sf.LINKS


def parameters(folder: str | pathlib.Path) -> dict[str, float]:
    """Lengths [m], masses [kg], CoM offsets [m], inertias [kg m^2] from the folder's xacro."""
    return numeric_properties(pathlib.Path(folder) / "robot.urdf.xacro")


def loop_jets(P: dict, th: np.ndarray) -> dict:
    """The loop's jets in th (``spatial_fourbar.loop_jets``) and the coupler's axes.

    Returns:
        ``A``, ``B``, ``phi``, ``cos_arg`` as ``spatial_fourbar.loop_jets``;
        ``coupler_axes`` (three jets: x = e the coupler line, y, z = the U cross axis x_A) and
        ``n`` (N, 3): the universal joint's moment axis x_A x y_B.
    """
    jets = sf.loop_jets(P, th, BRANCH)
    e = jets["e"]
    y_b = sf.constant_jet(sf.Y_AXIS, e[0].shape[0])
    z_c = sf.unit_jet(sf.cross_jet(e, y_b))                                   # eq. (S4)
    y_c = sf.cross_jet(z_c, e)                                                # eq. (S4)
    return {**jets, "coupler_axes": (e, y_c, z_c), "n": np.cross(z_c[0], y_b[0])}


def link_states(P: dict, th, thd, thdd) -> dict:
    """``spatial_fourbar.link_states`` of the RSUR, plus ``"loop"``: loop_jets()."""
    jets = loop_jets(P, th)
    return {**sf.link_states(P, jets, jets["coupler_axes"], th, thd, thdd), "loop": jets}


def torque_virtual_work(states: dict, gravity) -> np.ndarray:
    """Crank torque [N m], (N,), by virtual work: eq. (S8)."""
    return sf.torque_virtual_work(states, gravity)


def newton_euler(P: dict, states: dict, gravity) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Joint and loop wrenches (force [N], moment [N m], each (N, 3), world), eq. (S9)-(S12).

    Returns:
        ``{"loop1": coupler on rocker about B, "ball": crank on coupler about A,
        "rocker_pivot": base on rocker about B0, "crank_pivot": base on crank about O}``.
    """
    n = states["loop"]["n"]  # the universal joint's moment axis: eq. (S9)
    r = sf.coupler_rocker_forces(P, states, gravity, n, n @ sf.Y_AXIS)   # eq. (S9)-(S12)
    f, m = r["f"], r["mu"][:, None] * n               # universal joint: moment along n
    return {"loop1": (f, m), "ball": (r["f_a"], 0.0 * r["f_a"]),
            "rocker_pivot": (r["f_d"], r["m_d"] - m),                     # eq. (S11)
            "crank_pivot": (r["f_o"], r["m_o"])}                          # eq. (S12)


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
    wrenches = {"crank_pivot": ne["crank_pivot"], "ball_z": ne["ball"], "ball_y": ne["ball"],
                "ball_x": ne["ball"], "rocker_pivot": ne["rocker_pivot"], "loop1": ne["loop1"]}
    return pd.DataFrame({"t": np.asarray(trajectory.t, dtype=float),
                         "act_crank_pivot": torque_virtual_work(states, g),
                         **sf.wrench_columns(wrenches)})
