"""Checks of one model beyond pairwise agreement (rows with model_b = "-").

- ``energy``: power balance sum(act * actuated rate) - d/dt(T + V) [W], d/dt(T + V) from the
  exact rates of the mechanism's motion (`energy_rate` of the analytical module).
- ``forward_acc``: the analytical actuator forces fed to an engine's forward dynamics
  (Pinocchio `constraintDynamics`, MuJoCo `mj_forward`) at each sample; error of the actuated
  accelerations against the trajectory's [m/s^2].
- ``drift_window``: windowed RK4 replay of the engine under the analytical actuator forces:
  every `WINDOW` seconds the simulation restarts from the trajectory's exact state, and each
  window's figure is the largest distance of the end-effector (Tripteron) or platform centroid
  (3-RPS) from the trajectory within it [m]; the row's max_abs is the worst window, its rmse
  the RMS over the windows, its n_samples the number of windows. A fixed horizon measures the
  model, not the trajectory's length: these mechanisms are open-loop unstable under prescribed
  forces, so the drift of a single replay over the whole trajectory grows exponentially with
  the trajectory's duration.
"""

from __future__ import annotations

import importlib

import numpy as np

from tripteron_rps import chunks
from tripteron_rps.columns import COLUMNS
from tripteron_rps.engines import rk4

from .compare import Running, error_row

ACT = {"tripteron": ["act_x", "act_y", "act_z"], "rps": ["act_1", "act_2", "act_3"]}
ANALYTIC = {"tripteron": "tripteron_rps.tripteron.dynamics", "rps": "tripteron_rps.rps.dynamics"}
#: Replay window of ``drift_window`` [s]: short enough that the open-loop instability amplifies
#: an error by a bounded factor (gates.toml gives the measured figures), long enough that a 1 %
#: mass error in the actuator forces drifts far above the gate.
WINDOW = 0.5
#: Largest RK4 step of the replay per mechanism [s]: the drift tiers' figures hold up to it
#: (RK4's error grows as h^4). Tripteron: 1.5e-12 m at 1 ms, 1.6e-8 m at 10 ms (Pinocchio, eq.
#: (71)); 2 ms gives ~2.4e-11 m, 400x inside drift_exact. 3-RPS: measured at its catalogue's
#: 5-10 ms steps inside drift_exact_rps. A coarser TOML is replayed on a refined grid; a
#: coarser CSV is left out (its samples are all the forces there are).
RK4_STEP_MAX = {"tripteron": 2e-3, "rps": 1e-2}
#: MuJoCo's RK4 sub-step in the replay [s] (the engine's default is 1e-4 s). The replay's
#: figures are converged at this sub-step: measured worst windows at 1e-4 / 2.5e-4 / 5e-4 /
#: 1e-3 s: eq. (71) 1.086e-6 m at all four, rps_smooth 1.671e-8 / 1.672e-8 / 1.683e-8 /
#: 1.888e-8 m; 5e-4 s costs a fifth of 1e-4 s (the equality time constant is 2 ms at both).
MUJOCO_SUBSTEP = 5e-4


def actuated(params, traj, level):
    """Actuated-coordinate rates of the trajectory, shape (N, 3).

    Slider rates along the rails (Tripteron: p_i = r . e_i - b_i . e_i, so p_i' = r' . e_i) or
    leg-length rates (3-RPS); `level` is ``"qd"`` or ``"qdd"``.
    """
    x = {"qd": traj.qd, "qdd": traj.qdd}[level]
    if traj.mechanism == "tripteron":
        return x @ np.array([limb.axis for limb in params.limbs]).T
    return x


def cols(mechanism, names):
    """Column indices of `names` in the section-5 table of `mechanism`."""
    index = {c: i for i, c in enumerate(COLUMNS[mechanism])}
    return [index[n] for n in names]


class Energy:
    """Power-balance residual of every model's actuator forces, chunk by chunk (`add`)."""

    def __init__(self, params, mechanism):
        self.params, self.mech = params, mechanism
        self.module = importlib.import_module(ANALYTIC[mechanism])
        self.stats = {}

    def add(self, piece, tables):
        """One chunk: its trajectory `piece` and model name -> table of its samples."""
        rate = self.module.energy_rate(self.params, piece)
        speed = actuated(self.params, piece, "qd")
        for name, table in tables.items():
            power = np.sum(table[:, cols(self.mech, ACT[self.mech])] * speed, axis=1)
            self.stats.setdefault(name, Running()).add(power - rate)

    def rows(self, trajectory, tiers):
        """One ``energy`` row per model, over every chunk added."""
        return [error_row(self.mech, trajectory, name, "-", "energy", stats, tiers)
                for name, stats in self.stats.items()]


def energy_rows(params, traj, tables, tiers):
    """Power-balance residual of every model's actuator forces (whole tables)."""
    energy = Energy(params, traj.mechanism)
    energy.add(traj, tables)
    return energy.rows(traj.name, tiers)


class Forward:
    """Each engine's forward dynamics under the analytical forces, chunk by chunk (`add`).

    Each engine's closed state is carried from chunk to chunk (`chunks`, `forward_chunk`).
    """

    def __init__(self, params, mechanism, engines=("pinocchio", "mujoco")):
        self.params, self.mech = params, mechanism
        self.modules = {e: importlib.import_module(f"tripteron_rps.engines.{e}_engine.forward")
                        for e in engines}
        self.start = dict.fromkeys(engines)
        self.stats = {e: Running() for e in engines}

    def add(self, piece, analytic_table):
        """One chunk: its trajectory `piece` and the analytical table of its samples."""
        act = analytic_table[:, cols(self.mech, ACT[self.mech])]
        expected = actuated(self.params, piece, "qdd")
        for engine, module in self.modules.items():
            acc, self.start[engine] = module.forward_chunk(self.params, piece, act,
                                                           start=self.start[engine])
            self.stats[engine].add(acc - expected)

    def rows(self, trajectory, tiers):
        """One ``forward_acc`` row per engine, over every chunk added."""
        return [error_row(self.mech, trajectory, e, "-", "forward_acc", stats, tiers)
                for e, stats in self.stats.items()]


def forward_rows(params, traj, analytic_table, tiers, engines=("pinocchio", "mujoco")):
    """Actuated accelerations of each engine's forward dynamics under the analytical forces.

    The engines run chunk by chunk (`tripteron_rps.chunks`) on the whole table's samples.
    """
    forward = Forward(params, traj.mechanism, engines)
    for first, stop in chunks.spans(len(traj)):
        forward.add(chunks.piece(traj, first, stop), analytic_table[first:stop])
    return forward.rows(traj.name, tiers)


def drift_rows(params, fine, act, reference, tiers, window=WINDOW):
    """Windowed RK4 drift of each engine under the analytical forces on the half-step grid.

    Args:
        params: parameters (the engines' own, unperturbed).
        fine: the trajectory on the half-step grid t_0, t_0 + h/2, ... (odd length; RK4 step h).
        act: the analytical actuator forces on `fine` [N], shape (len(fine), 3).
        reference: the exact positions on the coarse grid fine.t[::2] [m], shape (N, 3).
        tiers: tolerance tiers.
        window: replay window [s] (rounded to a whole number of RK4 steps, at least one).

    Returns:
        One ``drift_window`` row per engine.
    """
    every = window_steps(fine.t, window)
    return [error_row(fine.mechanism, fine.name, engine, "-", "drift_window",
                      window_drift(engine, params, fine, act, reference, every), tiers)
            for engine in ("pinocchio", "mujoco")]


def window_drift(engine, params, fine, act, reference, every, windows=None):
    """Worst distance from the trajectory in each window of one engine's windowed replay [m].

    Args:
        engine: ``"pinocchio"`` or ``"mujoco"``.
        params: the engine's parameters.
        fine: half-step grid of the whole trajectory.
        act: actuator forces on `fine` [N], shape (len(fine), 3).
        reference: exact positions on the replayed span of fine.t[::2] [m], shape (N, 3).
        every: RK4 steps per window.
        windows: (first, stop): windows first..stop-1 only (None: all).

    Returns:
        shape (W,), one figure per window.
    """
    module = importlib.import_module(f"tripteron_rps.engines.{engine}_engine.forward")
    extra = {"substep": MUJOCO_SUBSTEP} if engine == "mujoco" else {}
    pos = module.simulate(params, fine, act, restart_every=every, windows=windows, **extra)
    return window_worst(np.linalg.norm(pos - reference, axis=1), every)


def window_steps(t_fine, window=WINDOW):
    """RK4 steps per replay window on the half-step grid `t_fine` [s] (at least one)."""
    h = t_fine[2] - t_fine[0]
    return max(1, int(round(window / h)))


def window_worst(dist, every):
    """Largest distance of each window of a windowed replay (`rk4.restart_samples`), shape (W,).

    `dist` (N,) is on the coarse grid; window j covers the samples after its start up to and
    including the next start (where the replay still holds the window's end state).
    """
    starts = rk4.restart_samples(dist.size, every)
    return np.maximum.reduceat(dist[1:], starts)


def left_out_row(mechanism, trajectory, quantity, engine):
    """A row for a check that was not run: no figures (empty), not gated (passes)."""
    nan = float("nan")
    return {"mechanism": mechanism, "trajectory": trajectory, "model_a": engine, "model_b": "-",
            "quantity": quantity, "n_samples": 0, "rmse": nan, "max_abs": nan, "tol": None,
            "passed": True}
