"""The wheel works outside the checkout: the models and parameter files ship inside it.

Built from a copy of the sources (the checkout stays clean), installed with `--target` into a
temporary folder (its dependencies are the running interpreter's), then run from another
temporary folder with only that install on PYTHONPATH: both engines solve a short Tripteron
trajectory from the packaged yaml and xacro, and the tables equal, bit for bit, the checkout's
(same code, same parameter files: any difference would be a file missing or read from
elsewhere).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import tripteron_rps as tr

ROOT = Path(__file__).resolve().parent.parent
SOURCES = ("tripteron_rps", "models", "pyproject.toml", "setup.py", "README.md")
TRAJ = """mechanism = "tripteron"
[time]
start = 0.0
stop = 0.02
step = 0.001
[motion]
X = "0.7 + 0.1*sin(4*t)"
Y = "0.4 + 0.1*sin(2*t)"
Z = "0.2 + 0.1*sin(2*t)"
"""


def _files(folder):
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*")
            if p.is_file() and "__pycache__" not in p.parts}


def _pip(cwd, *args):
    proc = subprocess.run([sys.executable, "-m", "pip", "-q", *args], capture_output=True,
                          text=True, cwd=cwd)
    assert proc.returncode == 0, proc.stderr


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(site folder holding the installed wheel, a scratch folder outside the checkout)."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", "MUJOCO_LOG.TXT")
    for name in SOURCES:
        (shutil.copytree if (ROOT / name).is_dir() else shutil.copy2)(
            ROOT / name, src / name, **({"ignore": ignore} if (ROOT / name).is_dir() else {}))
    dist, site = tmp / "dist", tmp / "site"
    _pip(tmp, "wheel", "--no-deps", "--no-build-isolation", str(src), "-w", str(dist))
    (wheel,) = dist.glob("*.whl")
    _pip(tmp, "install", "--no-deps", "--no-index", "--target", str(site), str(wheel))
    work = tmp / "work"
    work.mkdir()
    return site, work


def _env(site):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(site)
    return env


def _run(site, work, *args):
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=work,
                          env=_env(site))


def test_wheel_holds_every_model_file(installed):
    site, _ = installed
    assert _files(site / "tripteron_rps" / "models") == _files(ROOT / "models")


def test_installed_package_finds_its_own_models(installed):
    site, work = installed
    proc = _run(site, work, "-c", "import tripteron_rps, tripteron_rps.params as p; "
                "print(tripteron_rps.__file__); print(p.MODELS_DIR)")
    assert proc.returncode == 0, proc.stderr
    module, models = proc.stdout.split()
    assert Path(module).is_relative_to(site) and Path(models) == site / "tripteron_rps" / "models"


def test_installed_wheel_solves_outside_the_checkout(installed):
    site, work = installed
    (work / "traj.toml").write_text(TRAJ)
    models = ("pinocchio", "mujoco")
    procs = [subprocess.Popen([sys.executable, "-m", "tripteron_rps", "solve", "tripteron",
                               "traj.toml", "--model", model, "--out", f"{model}.csv"],
                              cwd=work, env=_env(site), stderr=subprocess.PIPE, text=True)
             for model in models]  # both at once: the start-up (imports, xacro) dominates
    errors = [p.communicate()[1] for p in procs]
    params, traj = tr.load_params("tripteron"), tr.load_trajectory(work / "traj.toml")
    for model, proc, err in zip(models, procs, errors, strict=True):
        assert proc.returncode == 0, err
        got = pd.read_csv(work / f"{model}.csv")
        want = tr.solve(params, traj, model=model)
        assert list(got.columns) == list(want.columns)
        # %.17g round-trips every float64: the same code on the same files gives the same bits
        assert np.array_equal(got.to_numpy(), want.to_numpy()), model


def test_installed_wheel_finds_the_catalogues_mechanism_folders(installed):
    """A mechanism folder of the catalogue is found by name in the installed package data."""
    site, work = installed
    proc = subprocess.run([sys.executable, "-m", "tripteron_rps", "check", "5bar_linkage_iso3d"],
                          cwd=work, env=_env(site), capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "usable" in proc.stdout
