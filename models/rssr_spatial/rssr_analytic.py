"""Analytical inverse dynamics of the spatial RSSR four-bar with a locked coupler spin.

models/rssr_spatial: the crank-rocker loop of ``tripteron_rps.spatial_fourbar`` (eq. (S1)-(S3),
(S5)-(S8) of models/rsur_spatial/README.md), the coupler held about its own line by the lock
of the ball hinge ``ball_x`` at its initial value (eq. (R4)), the crank torque by virtual work
(the lock does no work) and, from Newton-Euler of the coupler and the rocker, the ball forces,
the lock's reaction and the pivot wrenches (eq. (R9)-(R12)). The derivation is this folder's
README.md. World frame; sample-major arrays: scalars (N,), vectors (N, 3).
"""

from __future__ import annotations

import pathlib

import numpy as np
import pandas as pd

from tripteron_rps import spatial_fourbar as sf
from tripteron_rps.errors import InputError
from tripteron_rps.mechanism.description import effective_gravity
from tripteron_rps.xacro_properties import numeric_properties

BRANCH = -1.0         # sigma of eq. (S2): the rocker tip below its pivot at th = 0
LOCKED = "ball_x"     # the hinge about the coupler line, held by the lock
LINKS = sf.LINKS


def parameters(folder: str | pathlib.Path) -> dict[str, float]:
    """Lengths [m], masses [kg], CoM offsets [m], inertias [kg m^2] from the folder's xacro."""
    return numeric_properties(pathlib.Path(folder) / "robot.urdf.xacro")


def loop_jets(P: dict, th: np.ndarray, spin: float) -> dict:
    """The loop's jets in th and the coupler's axes for the lock angle `spin` [rad].

    Returns:
        ``A``, ``B``, ``phi``, ``cos_arg`` as ``spatial_fourbar.loop_jets``; ``coupler_axes``
        (three jets); ``y_hinge`` (N, 3): the axis of ``ball_y``; ``u`` (N, 3) [1/(N m) x N m]:
        the direction of the moment the hinge chain passes at A per unit lock torque (R9).
    """
    jets = sf.loop_jets(P, th, BRANCH)
    e = jets["e"]
    y1 = sf.unit_jet(sf.cross_jet(sf.constant_jet(sf.Z_AXIS, e[0].shape[0]), e))  # eq. (R4)
    z1 = sf.cross_jet(e, y1)                                                  # eq. (R4)
    c, s = np.cos(spin), np.sin(spin)
    y_c = tuple(c * a + s * b for a, b in zip(y1, z1, strict=True))           # eq. (R4)
    z_c = tuple(c * b - s * a for a, b in zip(y1, z1, strict=True))           # eq. (R4)
    zy = np.cross(sf.Z_AXIS, y1[0])
    u = zy / sf.dot(e[0], zy)[:, None]                                        # eq. (R9)
    return {**jets, "coupler_axes": (e, y_c, z_c), "y_hinge": y1[0], "u": u}


def link_states(P: dict, th, thd, thdd, spin: float) -> dict:
    """``spatial_fourbar.link_states`` of the RSSR, plus ``"loop"``: loop_jets()."""
    jets = loop_jets(P, th, spin)
    return {**sf.link_states(P, jets, jets["coupler_axes"], th, thd, thdd), "loop": jets}


def torque_virtual_work(states: dict, gravity) -> np.ndarray:
    """Crank torque [N m], (N,), by virtual work: eq. (S8) (the locked hinge does not move)."""
    return sf.torque_virtual_work(states, gravity)


def newton_euler(P: dict, states: dict, gravity) -> dict:
    """Joint and loop wrenches (force [N], moment [N m], (N, 3), world) and the lock torque.

    Returns:
        ``{"loop1": coupler on rocker about B, "ball": crank on coupler about A (the wrench of
        each of the three hinges), "rocker_pivot": base on rocker about B0, "crank_pivot":
        base on crank about O, "lock": lock torque [N m] (N,) on ball_x's child, about e}``.
    """
    u = states["loop"]["u"]  # the locked hinge's axis: eq. (R10)
    r = sf.coupler_rocker_forces(P, states, gravity, -u, 0.0)           # eq. (R10)-(R12)
    lock = r["mu"]
    m_a = lock[:, None] * u                              # eq. (R9)
    return {"loop1": (r["f"], 0.0 * r["f"]), "ball": (r["f_a"], m_a),
            "rocker_pivot": (r["f_d"], r["m_d"]),                          # eq. (R11)
            "crank_pivot": (r["f_o"], r["m_o"] + m_a), "lock": lock}      # eq. (R12)


def solve(mechanism, trajectory) -> pd.DataFrame:
    """Section-9 analytic model: crank torque, tree-joint, loop wrenches and lock reaction.

    Args:
        mechanism: the Mechanism (uses ``.folder``, ``.gravity`` [m/s^2] (3,), ``.locked``
            and ``.initial_configuration[ball_x]`` [rad], the lock angle).
        trajectory: ``.t`` (N,) [s], ``.q``, ``.qd``, ``.qdd`` (N, 1): the crank angle [rad]
            and its rates; ``.gravity`` (optional, m/s^2): a magnitude overriding the
            mechanism's (``effective_gravity``, the engines' rule).

    Returns:
        ``t``, ``act_crank_pivot`` [N m], ``<joint>_{fx..mz}`` for every moving joint,
        ``loop1_{fx..mz}`` and ``lock_ball_x`` [N m].

    Raises:
        InputError: the mechanism does not lock ball_x (the model assumes the lock).
    """
    if tuple(mechanism.locked) != (LOCKED,):
        raise InputError(f"rssr_analytic assumes locked_joints: [{LOCKED}], the yaml has "
                         f"{list(mechanism.locked)}", file=pathlib.Path(mechanism.folder)
                         / "robot.yaml")
    spin = float(mechanism.initial_configuration.get(LOCKED, 0.0))
    P = parameters(mechanism.folder)
    q, qd, qdd = (np.asarray(x, dtype=float)[:, 0] for x in
                  (trajectory.q, trajectory.qd, trajectory.qdd))
    g = effective_gravity(mechanism, getattr(trajectory, "gravity", None))
    states = link_states(P, q, qd, qdd, spin)
    ne = newton_euler(P, states, g)
    cols = {"t": np.asarray(trajectory.t, dtype=float),
            "act_crank_pivot": torque_virtual_work(states, g)}
    cols.update(sf.wrench_columns({
        name: ne["ball" if name.startswith("ball") else name]
        for name in ("crank_pivot", "ball_z", "ball_y", "ball_x", "rocker_pivot", "loop1")}))
    cols[f"lock_{LOCKED}"] = ne["lock"]
    return pd.DataFrame(cols)
