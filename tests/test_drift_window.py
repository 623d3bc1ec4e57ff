"""The windowed RK4 replay (`drift_window`): a gate on the model, not on the trajectory's length.

* Restart from the exact state: window j of a windowed replay is, to round-off, a fresh
  simulation started at window j's first sample (the engine's closed state there, 1e-14 m).
* Length-independence: eq. (71) run for 10 s (20 windows) passes the `drift_exact` tier like
  the catalogue's pi s (the test takes h = 4 ms, where RK4's local error is ~4^5 = 1e3 times
  the catalogue's 1 ms figure of 1.5e-12 m: still 1e-9 m, under the 1e-8 m tier), while a 1 %
  error of the end-effector mass in the analytical forces (0.07 N) drifts by ~1e-3 m in a
  window: 1e5 times the tier.
* CSV replay: a CSV with its derivatives on a uniform grid is replayed with every second sample
  as the RK4 half step; written at %.17g from the TOML's half-step grid it gives the TOML's
  figures exactly. A CSV without derivatives, or on a non-uniform grid, is left out with the
  reason, and its row has no figures.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from tripteron_rps import load_params, load_trajectory, solve_array
from tripteron_rps.engines import rk4
from tripteron_rps.engines.pinocchio_engine import forward as pinocchio_forward
from validate import checks
from validate.gates import load_tiers
from validate.report import render_readme, results_csv, results_frame
from validate.runner import drift_part, left_out, replay_refine, replay_windows

EQ71 = """mechanism = "tripteron"
[time]
start = 0.0
stop = {stop}
step = {step}
[motion]
X = "0.7 + 0.1*sin(4*t)"
Y = "0.4 + 0.1*sin(2*t)"
Z = "0.2 + 0.1*sin(2*t)"
"""
ROUNDOFF = 1e-13  # [m] positions from closures solved to 1e-14 m


def _eq71(tmp_path, stop, step, name="eq71"):
    path = tmp_path / f"{name}.toml"
    path.write_text(EQ71.format(stop=stop, step=step))
    return path


def test_restart_samples_and_window_worst():
    assert rk4.restart_samples(11, 4).tolist() == [0, 4, 8]
    assert rk4.restart_samples(9, 4).tolist() == [0, 4]  # sample 8 ends window 1
    assert rk4.restart_samples(5).tolist() == [0]
    dist = np.array([0.0, 1.0, 2.0, 0.5, 0.1, 0.2, 0.3, 9.0, 0.1])
    # windows of 3 steps: samples 1-3, 4-6, 7-8 (a sample at a restart ends its window)
    assert checks.window_worst(dist, 3).tolist() == [2.0, 0.3, 9.0]


def test_each_window_restarts_from_the_exact_state(tmp_path):
    """Window 2 of a windowed replay = a fresh replay from window 2's first sample."""
    params = load_params("tripteron")
    fine = load_trajectory(_eq71(tmp_path, 0.6, 0.004), refine=2)
    act = solve_array(params, fine)[:, checks.cols("tripteron", checks.ACT["tripteron"])]
    every = 75  # 0.3 s
    windowed = pinocchio_forward.simulate(params, fine, act, restart_every=every)
    cut = slice(2 * every, len(fine))
    second = dataclasses.replace(fine, t=fine.t[cut], q=fine.q[cut], qd=fine.qd[cut],
                                 qdd=fine.qdd[cut])
    fresh = pinocchio_forward.simulate(params, second, act[cut])
    assert np.abs(windowed[every + 1:] - fresh[1:]).max() <= ROUNDOFF
    whole = pinocchio_forward.simulate(params, fine, act)
    assert np.array_equal(windowed[:every + 1], whole[:every + 1])  # window 1 is the same run


def test_ten_seconds_of_eq71_pass_and_a_one_percent_mass_error_fails(tmp_path):
    tier = load_tiers()["drift_exact"]
    worst = drift_part(_eq71(tmp_path, 10.0, 0.004), {}, "pinocchio")
    assert worst.size == 20 and worst.max() <= tier.max_abs, worst.max()
    wrong = drift_part(_eq71(tmp_path, 1.0, 0.004, "short"), {"analytic": {"ee_mass": 1.01}},
                       "pinocchio")
    assert wrong.min() > 1e4 * tier.max_abs, wrong


def _csv(path, traj, derivatives=True):
    cols = {"t": traj.t}
    for j, n in enumerate(traj.names):
        cols[n] = traj.q[:, j]
        if derivatives:
            cols[n + "d"], cols[n + "dd"] = traj.qd[:, j], traj.qdd[:, j]
    pd.DataFrame(cols).to_csv(path, index=False, float_format="%.17g")
    return path


def test_a_csv_with_derivatives_on_a_uniform_grid_is_replayed_like_its_toml(tmp_path):
    toml = _eq71(tmp_path, 0.6, 0.002)  # RK4 step 2 ms = RK4_STEP_MAX: no refinement
    fine = load_trajectory(toml, refine=2)
    csv = _csv(tmp_path / "eq71_samples.csv", fine)
    assert left_out(load_trajectory(csv)) is None
    a, b = drift_part(toml, {}, "pinocchio"), drift_part(csv, {}, "pinocchio")
    assert a.shape == b.shape == (2,) and np.array_equal(a, b)


def test_a_csv_replay_is_left_out_with_its_reason(tmp_path):
    fine = load_trajectory(_eq71(tmp_path, 0.2, 0.004), refine=2)
    with pytest.warns(UserWarning, match="quintic spline"):
        bare = load_trajectory(_csv(tmp_path / "bare.csv", fine, derivatives=False))
    assert "derivatives are not given" in left_out(bare)
    keep = np.r_[0:20, 21:len(fine)]  # one sample missing: a step twice as long
    gappy = dataclasses.replace(fine, t=fine.t[keep], q=fine.q[keep], qd=fine.qd[keep],
                                qdd=fine.qdd[keep])
    assert "not uniform" in left_out(load_trajectory(_csv(tmp_path / "gap.csv", gappy)))
    row = checks.left_out_row("tripteron", "bare", "drift_window", "pinocchio")
    assert row["n_samples"] == 0 and row["passed"] and np.isnan(row["rmse"])
    text = results_csv(results_frame([row]))
    assert text.splitlines()[1] == "tripteron,bare,pinocchio,-,drift_window,0,,,,True"
    assert "left out" in render_readme(text, {"python": "3"})


@pytest.mark.parametrize("window", [0.5, 0.0001])
def test_window_steps_rounds_to_whole_steps(window):
    t = np.arange(0.0, 2.0, 0.0005)  # h = 1 ms
    assert checks.window_steps(t, window) == max(1, round(window / 1e-3))


def test_a_replay_shared_among_processes_gives_the_same_windows(tmp_path):
    """Windows 0-1 and 2-3 replayed as two parts (`--jobs`) = the four windows in one part, to
    round-off: every restart state is the engine's closed state at that sample (1e-14 m; the
    engine's passes over a shorter grid may round differently)."""
    path = _eq71(tmp_path, 1.8, 0.004)
    whole = drift_part(path, {}, "pinocchio")
    parts = [drift_part(path, {}, "pinocchio", (0, 2)), drift_part(path, {}, "pinocchio", (2, 4))]
    assert whole.shape == (4,)
    np.testing.assert_allclose(np.concatenate(parts), whole, rtol=0, atol=ROUNDOFF)


def test_a_coarse_step_is_replayed_at_the_gates_rk4_step(tmp_path):
    """A 10 ms file is replayed at <= RK4_STEP_MAX (RK4's error grows as h^4: at 10 ms itself
    the correct model's worst window, 1.6e-8 m, would exceed drift_exact's 1e-8 m)."""
    path = _eq71(tmp_path, 0.5, 0.01)
    traj = load_trajectory(path)
    m = replay_refine(traj)
    assert m == 8 and 0.01 / m <= checks.RK4_STEP_MAX["tripteron"]
    assert replay_windows(path) == 1
    worst = drift_part(path, {}, "pinocchio")
    assert worst.size == 1 and worst.max() <= load_tiers()["drift_exact"].max_abs, worst
