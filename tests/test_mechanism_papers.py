"""The Tripteron as a section-9 mechanism: the generic engine reproduces the special one.

Both solve the same tree and closures (the section-9 folder is generated from the same
parameter file), so every shared column agrees to round-off; 1e-9 N is far above round-off
(measured 4e-13 N on forces up to 72 N) and far below any modelling difference.
"""

import dataclasses

import numpy as np
import pytest

from tripteron_rps.api import solve
from tripteron_rps.engines.registry import indeterminate_columns, solve_mechanism
from tripteron_rps.mechanism import load_mechanism, papers
from tripteron_rps.mechanism.description import MODELS_DIR
from tripteron_rps.params import load_params
from tripteron_rps.trajectory import load_trajectory

EQ71 = MODELS_DIR.parent / "validate" / "trajectories" / "tripteron_paper_eq71.toml"


@pytest.mark.parametrize("variant", ["modified", "original"])
def test_generated_folder_is_current(variant):
    urdf, yaml_text = papers.tripteron_files(load_params("tripteron"), variant)
    folder = MODELS_DIR / papers.FOLDERS[variant]
    assert (folder / "robot.urdf").read_text() == urdf
    assert (folder / "robot.yaml").read_text() == yaml_text


@pytest.mark.parametrize("variant", ["modified", "original"])
def test_generic_engine_equals_the_tripteron_engine(variant):
    params = load_params("tripteron")
    full = load_trajectory(EQ71, "tripteron")
    traj = dataclasses.replace(full, t=full.t[:600:40], q=full.q[:600:40],
                               qd=full.qd[:600:40], qdd=full.qdd[:600:40])
    ref = solve(params, traj, model="pinocchio", variant=variant)
    mech = load_mechanism(papers.FOLDERS[variant])
    gen = solve_mechanism(mech, papers.rail_trajectory(params, traj, variant))
    for limb in "xyz":
        assert np.abs(ref[f"act_{limb}"] - gen[f"act_rail_{limb}"]).max() <= 1e-9
    indeterminate = indeterminate_columns(mech)
    shared = [c for c in ref.columns if c in gen.columns and c != "t"
              and c not in indeterminate and not c.startswith("le_")]
    assert len(shared) >= 3 * 2 * 3 * (2 if variant == "modified" else 1)
    for col in shared:
        assert np.abs(ref[col] - gen[col]).max() <= 1e-9, col
