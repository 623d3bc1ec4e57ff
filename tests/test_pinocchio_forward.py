"""Pinocchio forward dynamics: the forward check and forward simulation.

What is checked, and why the tolerances are what they are:

* Forward = inverse: the Pinocchio engine's own inverse-dynamics actuator forces, fed to
  `constraintDynamics` at the engine's closed states, give back the trajectory's accelerations
  (the actuated ones and every passive joint's) to `FORWARD_ROUNDOFF` = 1e-9 m/s^2 (rad/s^2):
  both are exact solutions of the same KKT system; accelerations are O(1-10 m/s^2), the
  constrained mass matrix has condition ~1e4, so round-off is ~1e-12 (measured <= 2e-12). The
  over-constrained Tripteron (12 constraint rows of rank 7) gives the same accelerations, and
  the modified mechanism's forces drive it the same way (its actuator forces are unique and
  equal). A 1 N change of one force must change the accelerations (the check can fail).
* RK4 is 4th order: halving h divides the end-point error by ~16 (accepted 16/2 .. 16*2, a
  loose band: the error constant still changes a little between the step sizes used;
  measured 18-22).
* Baumgarte stabilisation: a closure error decays as the critically damped
  e(t) = e0 (1 + w t) exp(-w t) (within 5 % of e0 at two times: RK4 at h = 1e-3 s resolves w t),
  and without it (w = 0) the error stays.
* At the catalogue's own step, the simulated Tripteron follows the trajectory to `DRIFT` = 1e-8 m
  over 0.3 s (measured ~1e-12) with closures <= 1e-10 m.
Trajectories are short, seeded sums of sines around a reachable pose (seed in each test).
"""

from __future__ import annotations

import numpy as np
import pytest

from tripteron_rps.columns import COLUMNS
from tripteron_rps.engines.pinocchio_engine import forward as pf
from tripteron_rps.engines.pinocchio_engine import inverse as pin_engine
from tripteron_rps.params import load_params
from tripteron_rps.trajectory import Trajectory

FORWARD_ROUNDOFF = 1e-9  # [m/s^2, rad/s^2]
DRIFT = 1e-8  # [m]
CLOSURE = 1e-10  # [m]
ACT = {"tripteron": ["act_x", "act_y", "act_z"], "rps": ["act_1", "act_2", "act_3"]}
CENTRE = {"tripteron": np.array([0.7, 0.4, 0.2]), "rps": np.full(3, 0.3)}  # [m]
AMPLITUDE = {"tripteron": 0.04, "rps": 0.02}  # [m] per coordinate, at most


def _sines(mechanism, seed, t, gravity=None):
    """Seeded trajectory q = centre + sum_j a_j sin(w_j t + phi_j), exact derivatives."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(0.2, 0.5, (2, 3)) * AMPLITUDE[mechanism]  # [m]
    w = rng.uniform(2.0, 8.0, (2, 3))  # [rad/s]
    phi = rng.uniform(0.0, 2 * np.pi, (2, 3))
    arg = w[None] * t[:, None, None] + phi[None]
    q = CENTRE[mechanism] + np.sum(a * np.sin(arg), axis=1)
    qd = np.sum(a * w * np.cos(arg), axis=1)
    qdd = -np.sum(a * w**2 * np.sin(arg), axis=1)
    return Trajectory.from_arrays(mechanism, t, q, qd, qdd, gravity=gravity, name=f"seed{seed}")


def _engine_forces(params, traj, variant="modified"):
    table = pin_engine.solve(params, traj, variant)
    return table[:, [COLUMNS[traj.mechanism].index(c) for c in ACT[traj.mechanism]]]


def _actuated_qdd(params, traj):
    if traj.mechanism == "tripteron":
        return traj.qdd @ np.array([limb.axis for limb in params.limbs]).T
    return traj.qdd


CASES = [("tripteron", "modified", None, 11), ("tripteron", "original", None, 12),
         ("rps", "modified", None, 13), ("rps", "modified", 0.0, 14)]


@pytest.mark.parametrize(("mechanism", "variant", "gravity", "seed"), CASES)
def test_forward_returns_the_trajectory_accelerations(mechanism, variant, gravity, seed):
    """Forward dynamics with the engine's inverse-dynamics forces: qdd back to round-off."""
    params = load_params(mechanism)
    traj = _sines(mechanism, seed, np.linspace(0.0, 0.2, 11), gravity)
    act = _engine_forces(params, traj, variant)
    case = f"{mechanism}/{variant}/g={gravity}/seed {seed}"
    acc = pf.forward_accelerations(params, traj, act, variant)
    assert acc.shape == (len(traj), 3), case
    err = np.abs(acc - _actuated_qdd(params, traj)).max()
    assert err <= FORWARD_ROUNDOFF, f"{case}: actuated {err:.3e}"
    out = pf.forward_detailed(params, traj, act, variant)
    err = np.abs(out["qdd"] - out["qdd_kinematic"]).max()
    assert err <= FORWARD_ROUNDOFF, f"{case}: passive joints {err:.3e}"
    assert out["iterations"] < pf.PROX_MAX_ITER, case


def test_original_variant_driven_by_the_modified_forces():
    """The over-constrained Tripteron needs the same actuator forces as the modified one
    (docs/columns.md: only its joint moments are indeterminate), so the modified forces give
    the trajectory's accelerations in the original mechanism."""
    params = load_params("tripteron")
    traj = _sines("tripteron", 21, np.linspace(0.0, 0.2, 11))
    act = _engine_forces(params, traj, "modified")
    acc = pf.forward_accelerations(params, traj, act, "original")
    assert np.abs(acc - _actuated_qdd(params, traj)).max() <= FORWARD_ROUNDOFF


@pytest.mark.parametrize("mechanism", ["tripteron", "rps"])
def test_forward_check_can_fail(mechanism):
    """1 N more on the first actuator changes the accelerations by far more than round-off."""
    params = load_params(mechanism)
    traj = _sines(mechanism, 31, np.linspace(0.0, 0.1, 3))
    act = _engine_forces(params, traj)
    act[:, 0] += 1.0  # [N]
    err = np.abs(pf.forward_accelerations(params, traj, act) - _actuated_qdd(params, traj))
    assert err.max() > 1e-3, mechanism  # [m/s^2]: 1 N on masses of a few kg is ~0.1 m/s^2


def _fine(mechanism, seed, h, t_end):
    return _sines(mechanism, seed, np.arange(int(round(2 * t_end / h)) + 1) * (h / 2))


def _exact_positions(params, fine):
    """Exact EE point r (Tripteron: the input) or platform centroid (engine pose), coarse grid."""
    if fine.mechanism == "tripteron":
        return fine.q[::2]
    table = pin_engine.solve(params, fine)
    return table[::2, [COLUMNS["rps"].index(c) for c in ("px", "py", "pz")]]


@pytest.mark.parametrize("mechanism", ["tripteron", "rps"])
def test_rk4_converges_at_fourth_order(mechanism):
    """End-point error over 0.4 s at h = 0.04, 0.02, 0.01 s: each halving divides it by ~16.

    The 3-RPS case also checks the free flyer's Munthe-Kaas stages (without them: ratio ~3)."""
    params = load_params(mechanism)
    errors = []
    for h in (0.04, 0.02, 0.01):  # [s]
        fine = _fine(mechanism, 41, h, 0.4)
        pos = pf.simulate(params, fine, _engine_forces(params, fine))
        errors.append(np.linalg.norm(pos[-1] - _exact_positions(params, fine)[-1]))
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert errors[-1] > 1e-11, f"{mechanism}: errors {errors} at round-off, test too weak"
    assert np.all((ratios > 8.0) & (ratios < 32.0)), f"{mechanism}: {errors}, ratios {ratios}"


def test_simulation_follows_the_trajectory():
    """At h = 1e-3 s (the Tripteron catalogue's step) the drift is round-off over 0.3 s, the
    closures hold, the grid and `t_end` are honoured, and an even grid is refused."""
    params = load_params("tripteron")
    fine = _fine("tripteron", 51, 1e-3, 0.3)
    act = _engine_forces(params, fine)
    out = pf.simulate_detailed(params, fine, act)
    assert np.allclose(out["t"], fine.t[::2], rtol=0, atol=1e-15)
    drift = np.linalg.norm(out["position"] - fine.q[::2], axis=1).max()
    assert drift <= DRIFT, f"drift {drift:.3e} m"
    assert out["closure"].max() <= CLOSURE, f"closure {out['closure'].max():.3e} m"
    short = pf.simulate(params, fine, act, t_end=0.1)
    assert short.shape == (101, 3) and np.array_equal(short, out["position"][:101])
    even = Trajectory.from_arrays("tripteron", fine.t[:-1], fine.q[:-1], fine.qd[:-1],
                                  fine.qdd[:-1])
    with pytest.raises(ValueError, match="odd number"):
        pf.simulate(params, even, act[:-1])


@pytest.mark.parametrize("mechanism", ["tripteron", "rps"])
def test_baumgarte_closes_an_opened_loop(mechanism):
    """From rest with one passive hinge turned by 1e-6 rad (loop opened), no gravity and no
    actuator force: every constraint point's separation obeys e'' + 2 w e' + w^2 e = 0 with
    e'(0) = 0, so the largest one follows e0 (1 + w t) exp(-w t); with w = 0 it stays e0."""
    params = load_params(mechanism).with_gravity(0.0)
    traj = _sines(mechanism, 61, np.zeros(1))
    q0 = pf._exact_states(params, traj, "modified", [0])[0][0]
    h, w = 1e-3, pf.BAUMGARTE_OMEGA  # [s], [rad/s]
    for omega in (w, 0.0):
        fwd = pf._Forward(params, "modified", omega)
        q, v = q0.copy(), np.zeros(fwd.model.nv)
        q[_passive_q(fwd)] += 1e-6  # [rad]
        e0 = fwd.observe(q)[1]
        errors = {}
        for k in range(1, 201):
            q, v = pf._rk4_step(fwd, q, v, h, np.zeros(3), np.zeros(3), np.zeros(3))
            if k in (50, 100):
                errors[k * h] = fwd.observe(q)[1]
        for t, e in errors.items():
            expected = e0 * (1 + omega * t) * np.exp(-omega * t)
            assert abs(e - expected) <= 0.05 * e0, f"{mechanism} w={omega}: t={t} {e:.3e}"


def _passive_q(fwd):
    """Configuration index of the first passive 1-dof joint (Tripteron pu_x, 3-RPS rl_1)."""
    m = fwd.model
    v_to_q = {m.idx_vs[j]: m.idx_qs[j] for j in range(1, m.njoints) if m.nvs[j] == 1}
    return next(v_to_q[int(i)] for i in fwd.sys.passive if int(i) in v_to_q)
