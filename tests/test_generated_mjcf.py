"""Every MJCF in `models/<mech>/generated/` compiles and steps 100 steps without any MuJoCo warning.

As MuJoCo Menagerie's `test/model_test.py`: a model that MuJoCo flags while simulating is not
a model to trust for inverse dynamics. The warnings (`mjtWarning`) are a bad inertia (not
positive definite, or violating the triangle inequality), a full contact or constraint buffer,
and NaN / huge qpos, qvel, qacc or ctrl; each counts in `d.warning[i].number`. The mechanisms
step unactuated from their stored assembled keyframe (key 0, if the file has one) for 100
default time steps, under gravity, with the loop closures as equality constraints.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pytest

MODELS = Path(__file__).resolve().parent.parent / "models"
N_STEPS = 100


def mjcf_files() -> list[Path]:
    """The MJCF documents (root element <mujoco>) among the generated models."""
    return sorted(p for p in MODELS.glob("*/generated/*.xml")
                  if ET.parse(p).getroot().tag == "mujoco")


def test_generated_mjcf_exist():
    """Both mechanisms have a generated MJCF (one per Tripteron variant allowed)."""
    names = " ".join(p.name for p in mjcf_files())
    for mechanism in ("tripteron", "rps"):
        assert mechanism in names, f"no generated MJCF for {mechanism} in {MODELS}: {names}"


@pytest.mark.parametrize("path", mjcf_files(), ids=lambda p: p.name)
def test_mjcf_compiles_and_steps_without_warning(path):
    m = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco.MjData(m)
    if m.nkey:
        mujoco.mj_resetDataKeyframe(m, d, 0)
    for _ in range(N_STEPS):
        mujoco.mj_step(m, d)
    warnings = {
        mujoco.mjtWarning(i).name: d.warning[i].number
        for i in range(mujoco.mjtWarning.mjNWARNING)
        if d.warning[i].number
    }
    assert not warnings, f"{path.name}: MuJoCo warnings after {N_STEPS} steps: {warnings}"
    assert np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all(), path.name
