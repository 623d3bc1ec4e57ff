"""Shared cases and tolerance tiers of the Tripteron model tests (engine-free, seeded).

Tolerance tiers (one place, each with its reason):

* ``TOL_WRENCH`` 1e-10 N, N m (round-off): residuals of Newton and Euler equations whose terms are
  at most ~1e2 N (the z limb carries ~90 N on eq. (71)), i.e. ~1e4 times double round-off.
* ``TOL_POWER`` 1e-9 W (round-off): power balance, terms ~1e1 W.
* ``TOL_FD`` 1e-8 (m, m/s, rad/s and their rates): 5-point central differences with step
  ``H_FD`` = 1e-3 s have truncation error h^4/30 max|f^(5)|, <= 1e-9 for fifth derivatives up
  to 3e4 (rad or m)/s^5 (the link rates on these trajectories), and round-off ~1.5 eps |f| / h
  ~ 1e-12; measured on eq. (71): 1.4e-11 (velocities), 5.2e-10 (angular accelerations). Every
  erratum this tier is meant to detect is >= 1e-3.
* ``TOL_EXACT`` 1e-12: quantities that agree by construction up to a few roundings of O(1)
  numbers (loop closure of the solved positions, single sample vs batch).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from tripteron_rps.columns import TRIPTERON_COLUMNS
from tripteron_rps.params import load_params
from tripteron_rps.trajectory import Trajectory

TOL_WRENCH = 1e-10  # [N, N m]
TOL_POWER = 1e-9  # [W]
TOL_FD = 1e-8  # [SI]
TOL_EXACT = 1e-12  # [SI]
H_FD = 1e-3  # [s]
LIMBS = ("x", "y", "z")
#: A 0.2 s piece of eq. (71) as a TOML trajectory file, for the harness tests.
SHORT_EQ71_TOML = """mechanism = "tripteron"
description = "short piece of eq. (71) for the harness tests"
[time]
start = 0.0
stop = 0.2
step = 0.002
[motion]
X = "0.7 + 0.1*sin(4*t)"
Y = "0.4 + 0.1*sin(2*t)"
Z = "0.2 + 0.1*sin(2*t)"
"""


def params(**changes):
    """The repository's Tripteron parameters, with dataclass fields replaced."""
    return dataclasses.replace(load_params("tripteron"), **changes)


def eq71(t):
    """Paper eq. (71) and its exact derivatives: (r, rd, rdd), each shape (N, 3) [m, m/s, m/s^2]."""
    t = np.asarray(t, dtype=float)
    s4, c4, s2, c2 = np.sin(4 * t), np.cos(4 * t), np.sin(2 * t), np.cos(2 * t)
    r = np.stack([0.7 + 0.1 * s4, 0.4 + 0.1 * s2, 0.2 + 0.1 * s2], axis=1)
    rd = np.stack([0.4 * c4, 0.2 * c2, 0.2 * c2], axis=1)
    rdd = np.stack([-1.6 * s4, -0.4 * s2, -0.4 * s2], axis=1)
    return r, rd, rdd


def eq71_trajectory(step=1e-3, gravity=None):
    """Eq. (71) over t in [0, pi] s at `step` [s], with exact derivatives."""
    t = step * np.arange(int(np.floor(np.pi / step + 1e-9)) + 1)
    return Trajectory.from_arrays("tripteron", t, *eq71(t), gravity=gravity)


def multisine(seed):
    """A seeded smooth motion around (0.7, 0.4, 0.2) m, within +-0.1 m per axis.

    Returns:
        function t -> (r, rd, rdd), each shape (N, 3), exact derivatives.
    """
    rng = np.random.default_rng(seed)
    amp = rng.uniform(0.0, 0.05, (2, 3))  # [m]
    freq = rng.uniform(0.5, 6.0, (2, 3))  # [rad/s]
    phase = rng.uniform(0.0, 2 * np.pi, (2, 3))
    centre = np.array([0.7, 0.4, 0.2])

    def motion(t):
        arg = freq[:, None, :] * np.asarray(t, dtype=float)[None, :, None] + phase[:, None, :]
        r = centre + (amp[:, None, :] * np.sin(arg)).sum(0)
        rd = (amp[:, None, :] * freq[:, None, :] * np.cos(arg)).sum(0)
        rdd = -(amp[:, None, :] * freq[:, None, :] ** 2 * np.sin(arg)).sum(0)
        return r, rd, rdd

    return motion


def random_states(seed, n=2000):
    """Seeded random (r, rd, rdd), each (n, 3), over a box of reachable poses and brisk rates."""
    rng = np.random.default_rng(seed)
    r = rng.uniform([0.45, 0.2, 0.0], [0.85, 0.6, 0.4], (n, 3))  # [m]
    rd = rng.uniform(-1.0, 1.0, (n, 3))  # [m/s]
    rdd = rng.uniform(-10.0, 10.0, (n, 3))  # [m/s^2]
    return r, rd, rdd


def states_trajectory(r, rd, rdd, gravity=None):
    """A `Trajectory` of arbitrary states (time is only a label here)."""
    return Trajectory.from_arrays("tripteron", np.arange(len(r), dtype=float), r, rd, rdd,
                                  gravity=gravity)


def columns(table, prefix):
    """Named output columns as arrays: `prefix` + limb + component -> shape (3 limbs, N, 3).

    Args:
        table: `solve` output, shape (N, len(TRIPTERON_COLUMNS)).
        prefix: e.g. ``"pu"``; `component` ``f`` gives (fx, fy, fz), ``m`` (mx, my, mz).
    """
    joint, comp = prefix.split("_")
    idx = [[TRIPTERON_COLUMNS.index(f"{joint}_{limb}_{comp}{a}") for a in "xyz"] for limb in LIMBS]
    return np.stack([table[:, i] for i in idx])


def act(table):
    """Actuator forces act_x, act_y, act_z [N], shape (3 limbs, N)."""
    return np.stack([table[:, TRIPTERON_COLUMNS.index(f"act_{limb}")] for limb in LIMBS])


def derivative5(f, t, h=H_FD):
    """5-point central difference of f(t) (an array-valued function) at times `t` [s]."""
    return (f(t - 2 * h) - 8 * f(t - h) + 8 * f(t + h) - f(t + 2 * h)) / (12 * h)
