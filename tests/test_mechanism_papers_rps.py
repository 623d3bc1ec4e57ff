"""The 3-RPS as a section-9 mechanism (`models/rps/`): the generic engines reproduce the
special 3-RPS engines and the analytical model.

The folder is generated from the same parameter file as the special engines' tree; it hangs
the platform on leg 1's ball (three revolutes) where the special tree has a floating platform
and three ball closures, so the two engines solve the same rigid-body physics in other
coordinates. Every model closes its loops to 1e-12 m and solves its forces in double
precision, so they agree to round-off: 1e-9 N (the harness's `roundoff` max tier, gates.toml)
is far above the measured differences (<= 7e-11 N on forces up to 11 N; the special Pinocchio
engine sits ~5e-11 N from the analytical model on rps_smooth) and far below any modelling
difference (a 1 % mass error moves the actuator forces by ~1e-2 N).
"""

import dataclasses
import io

import numpy as np
import pytest

from tripteron_rps.api import solve
from tripteron_rps.check import check
from tripteron_rps.engines.registry import indeterminate_columns, solve_mechanism
from tripteron_rps.errors import WorkspaceError
from tripteron_rps.mechanism import load_mechanism, papers_rps
from tripteron_rps.mechanism.description import MODELS_DIR
from tripteron_rps.params import load_params
from tripteron_rps.trajectory import load_trajectory

TRAJECTORIES = MODELS_DIR.parent / "validate" / "trajectories"
ROUNDOFF = 1e-9  # [N, N m]
#: the papers' 3-RPS columns -> the folder's (docs/columns.md, mechanism/paper_columns.py)
WRENCHES = {"rl_1": "rl_1", "rl_2": "rl_2", "rl_3": "rl_3", "pu_1": "pu_1", "pu_2": "pu_2",
            "pu_3": "pu_3", "sp_1": "sp_1_rev0", "sp_2": "loop1", "sp_3": "loop2"}
COMPONENTS = ("fx", "fy", "fz", "mx", "my", "mz")


def _head(name, n=120):
    """The first `n` samples of a catalogue trajectory at its own step (the engines' warm
    starts follow the file's sampling)."""
    full = load_trajectory(TRAJECTORIES / f"{name}.toml", "rps")
    return dataclasses.replace(full, t=full.t[:n], q=full.q[:n], qd=full.qd[:n], qdd=full.qdd[:n])


def test_generated_folder_is_current():
    urdf, yaml_text = papers_rps.rps_files(load_params("rps"))
    assert (MODELS_DIR / "rps" / "robot.urdf").read_text() == urdf
    assert (MODELS_DIR / "rps" / "robot.yaml").read_text() == yaml_text


def test_check_passes():
    out, err = io.StringIO(), io.StringIO()
    assert check(MODELS_DIR / "rps", out, err) == 0, err.getvalue()
    assert "usable" in out.getvalue() and "0 idle" in out.getvalue()


@pytest.fixture(scope="module")
def solved():
    """Per trajectory: the analytical table, the special and the generic engines' tables."""
    params, mech = load_params("rps"), load_mechanism(MODELS_DIR / "rps")
    out = {}
    for name in ("rps_smooth", "rps_paper_literal_gravity", "rps_quintic"):
        traj = _head(name)
        legs = papers_rps.leg_trajectory(params, traj)
        out[name] = (solve(params, traj, model="analytic"),
                     {m: solve(params, traj, model=m) for m in ("pinocchio", "mujoco")},
                     {m: solve_mechanism(mech, legs, m) for m in ("pinocchio", "mujoco")})
    return out


@pytest.mark.parametrize("name", ["rps_smooth", "rps_paper_literal_gravity", "rps_quintic"])
@pytest.mark.parametrize("model", ["pinocchio", "mujoco"])
def test_generic_engine_equals_the_rps_engine_and_the_analytical_model(solved, name, model):
    analytic, special, generic = solved[name]
    gen, ref = generic[model], special[model]
    for k in "123":
        assert np.abs(ref[f"act_{k}"] - gen[f"act_pu_{k}"]).max() <= ROUNDOFF
        assert np.abs(analytic[f"act_{k}"] - gen[f"act_pu_{k}"]).max() <= ROUNDOFF
    for paper, folder in WRENCHES.items():
        for c in COMPONENTS:
            assert np.abs(ref[f"{paper}_{c}"] - gen[f"{folder}_{c}"]).max() <= ROUNDOFF, paper
            assert np.abs(analytic[f"{paper}_{c}"] - gen[f"{folder}_{c}"]).max() <= ROUNDOFF


@pytest.mark.parametrize("name", ["rps_smooth", "rps_paper_literal_gravity", "rps_quintic"])
def test_both_generic_engines_agree_on_every_column(solved, name):
    pin, mj = solved[name][2]["pinocchio"], solved[name][2]["mujoco"]
    assert list(pin.columns) == list(mj.columns) and len(pin.columns) == 1 + 6 + 6 * 11
    assert indeterminate_columns(load_mechanism(MODELS_DIR / "rps")) == set()
    for col in pin.columns:
        assert np.abs(pin[col] - mj[col]).max() <= ROUNDOFF, col


def test_the_ball_in_the_tree_transmits_no_moment(solved):
    """sp_1 (the three revolutes through massless links) is a ball: zero moment at its centre."""
    gen = solved["rps_smooth"][2]["pinocchio"]
    for joint in ("sp_1_rev0", "sp_1_rev1", "sp_1_rev2", "loop1", "loop2"):
        for c in ("mx", "my", "mz"):
            assert np.abs(gen[f"{joint}_{c}"]).max() <= ROUNDOFF


def test_leg_trajectory_refuses_what_every_model_refuses():
    """Leg lengths outside (L_upper, L_lower + L_upper]: the analytical workspace decision."""
    params, traj = load_params("rps"), _head("rps_smooth", 3)
    bad = dataclasses.replace(traj, q=traj.q + 0.2)  # d_k ~ 0.5 m > 0.36 m
    with pytest.raises(WorkspaceError):
        papers_rps.leg_trajectory(params, bad)
    legs = papers_rps.leg_trajectory(params, traj)
    assert legs.names == ("pu_1", "pu_2", "pu_3")
    assert np.allclose(legs.q + params.upper.length, traj.q, rtol=0, atol=1e-15)
