"""The papers' tables from the generic core (`solve(..., core="generic")`) equal the special
engines' tables on every column.

Both cores solve the same rigid-body physics from the same parameter file (the section-9
folders are generated from it), closing the loops to 1e-12 m in double precision, and the map
between their columns is exact (the same joints, bodies, world axes and moment points:
mechanism/paper_columns.py), so every column agrees to round-off: 1e-9 (N, N m, m, and the
unitless quaternion; the harness's `roundoff` max tier) is far above the measured differences
(<= 4e-11 N on forces up to 72 N) and far below any modelling difference. The original
Tripteron's moment columns are excepted: they are not unique (three self-stress couples), and
the reports do not gate them either.
"""

import dataclasses
import shutil

import numpy as np
import pytest

from tripteron_rps.api import solve
from tripteron_rps.cli import main
from tripteron_rps.errors import InputError
from tripteron_rps.mechanism.description import MODELS_DIR
from tripteron_rps.params import load_params
from tripteron_rps.trajectory import load_trajectory

TRAJECTORIES = MODELS_DIR.parent / "validate" / "trajectories"
ROUNDOFF = 1e-9
CASES = [("tripteron", "tripteron_paper_eq71", "modified"),
         ("tripteron", "tripteron_paper_eq71", "original"),
         ("rps", "rps_smooth", "modified"), ("rps", "rps_paper_literal_gravity", "modified")]


def _head(mech, name, n=80):
    full = load_trajectory(TRAJECTORIES / f"{name}.toml", mech)
    return dataclasses.replace(full, t=full.t[:n], q=full.q[:n], qd=full.qd[:n], qdd=full.qdd[:n])


@pytest.mark.parametrize("mech,name,variant", CASES)
@pytest.mark.parametrize("model", ["pinocchio", "mujoco"])
def test_generic_core_table_equals_the_special_engine_table(mech, name, variant, model):
    params, traj = load_params(mech), _head(mech, name)
    special = solve(params, traj, model=model, variant=variant)
    generic = solve(params, traj, model=model, variant=variant, core="generic")
    assert list(generic.columns) == list(special.columns)
    moments = [c for c in special.columns if c[-3:-1] == "_m"]
    assert len(moments) == 27
    for col in special.columns:
        if variant == "original" and col in moments:
            continue  # indeterminate: not unique, not gated
        assert np.abs(generic[col] - special[col]).max() <= ROUNDOFF, col


def test_original_forces_equal_the_modified_ones():
    """The over-constrained Tripteron's forces are unique: both cores give the modified's."""
    params, traj = load_params("tripteron"), _head("tripteron", "tripteron_paper_eq71", 20)
    modified = solve(params, traj, model="pinocchio", core="generic")
    original = solve(params, traj, model="pinocchio", variant="original", core="generic")
    forces = [c for c in modified.columns if c[-3:-1] == "_f" or c.startswith("act_")]
    assert np.abs(modified[forces] - original[forces]).to_numpy().max() <= ROUNDOFF


def test_other_parameters_get_their_own_folder(tmp_path):
    """`--params FILE`: the folder is generated from that file, not taken from the catalogue."""
    src = MODELS_DIR / "rps" / "rps.yaml"
    text = src.read_text().replace("mass: {value: 1.013, unit: kg", "mass: {value: 1.113, unit: kg")
    assert text != src.read_text()
    (tmp_path / "heavy.yaml").write_text(text)
    heavy, traj = load_params(tmp_path / "heavy.yaml"), _head("rps", "rps_quintic", 20)
    special = solve(heavy, traj, model="pinocchio")
    generic = solve(heavy, traj, model="pinocchio", core="generic")
    catalogue = solve(load_params("rps"), traj, model="pinocchio")
    assert np.abs(generic - special).to_numpy().max() <= ROUNDOFF
    assert np.abs(generic["act_1"] - catalogue["act_1"]).max() > 1e-3


def test_core_errors():
    params, traj = load_params("rps"), _head("rps", "rps_quintic", 3)
    with pytest.raises(InputError, match="core 'generic' is an engine's"):
        solve(params, traj, core="generic")
    with pytest.raises(InputError, match="unknown core"):
        solve(params, traj, model="pinocchio", core="fast")


def test_cli_core_generic(tmp_path, capsys):
    shutil.copy(TRAJECTORIES / "rps_quintic.toml", tmp_path / "q.toml")
    out = tmp_path / "g.csv"
    assert main(["solve", "rps", str(tmp_path / "q.toml"), "--model", "mujoco", "--core",
                 "generic", "--out", str(out)]) == 0
    assert out.read_text().startswith("t,d1,d2,d3,px,")
    assert main(["solve", "rps", str(tmp_path / "q.toml"), "--core", "generic", "--out",
                 str(tmp_path / "a.csv")]) == 2
    assert "error: --core generic" in capsys.readouterr().err
    assert not (tmp_path / "a.csv").exists()
