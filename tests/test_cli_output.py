"""`tripteron-rps solve` output options and start-up: --out -, --precision, --state, --report,
progress bars, the BLAS thread limit, and a command line that imports nothing heavy to print
its help or a usage error."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from threadpoolctl import threadpool_info

import tripteron_rps as tr
from tripteron_rps import progress
from tripteron_rps.columns import COLUMNS, is_output_column

HEAVY = ("numpy", "pandas", "scipy", "sympy", "yaml", "mujoco", "pinocchio", "tripteron_rps.api")
STEP = 1e-3  # [s] sample step of the short trajectories
SHORT = """mechanism = "{mech}"
[time]
start = 0.0
stop = 0.2
step = 0.001
[motion]
{motion}
"""
MOTION = {"tripteron": 'X = "0.7 + 0.1*sin(4*t)"\nY = "0.4 + 0.1*sin(2*t)"\n'
                       'Z = "0.2 + 0.1*sin(2*t)"',
          "rps": 'd1 = "0.30 + 0.02*sin(3*t)"\nd2 = "0.31 + 0.02*sin(2*t)"\n'
                 'd3 = "0.32 + 0.02*cos(2*t)"'}


@pytest.fixture
def short(tmp_path):
    """Path of a 201-sample trajectory of a mechanism."""
    def make(mech):
        path = tmp_path / f"{mech}.toml"
        path.write_text(SHORT.format(mech=mech, motion=MOTION[mech]))
        return path
    return make


def _imports(*args):
    """Exit status, stderr and the modules a fresh `python -m tripteron_rps ARGS` imported."""
    proc = subprocess.run([sys.executable, "-X", "importtime", "-m", "tripteron_rps", *args],
                          capture_output=True, text=True)
    mods = {line.split("|")[-1].strip() for line in proc.stderr.splitlines()
            if line.startswith("import time:")}
    return proc.returncode, proc.stdout, mods


@pytest.mark.parametrize(("args", "status"), [(["--help"], 0), (["solve", "--help"], 0),
                                              (["solve", "tripteron"], 2), (["bogus"], 2)])
def test_help_and_usage_errors_import_nothing_heavy(args, status):
    code, out, mods = _imports(*args)
    assert code == status
    assert not mods & set(HEAVY), sorted(mods & set(HEAVY))
    if status == 0:
        assert out.startswith("usage: tripteron-rps")


def test_package_import_is_lazy_but_complete():
    # PEP 562: `import tripteron_rps` loads no numpy; every public name still resolves
    code = "import sys, tripteron_rps; assert 'numpy' not in sys.modules"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert all(getattr(tr, name) is not None for name in tr.__all__)
    assert tr.solve.__module__ == "tripteron_rps.api"


def test_out_dash_writes_the_same_bytes_to_stdout(run_cli, short, tmp_path):
    path = short("tripteron")
    status, stdout, err = run_cli("solve", "tripteron", path, "--out", "-")
    assert status == 0, err
    assert run_cli("solve", "tripteron", path, "--out", tmp_path / "o.csv")[0] == 0
    assert stdout == (tmp_path / "o.csv").read_text()


def test_precision_rounds_to_n_significant_digits(run_cli, short, tmp_path):
    path = short("rps")
    assert run_cli("solve", "rps", path, "--out", tmp_path / "full.csv")[0] == 0
    status, _, err = run_cli("solve", "rps", path, "--out", tmp_path / "p6.csv",
                             "--precision", "6")
    assert status == 0, err
    full = pd.read_csv(tmp_path / "full.csv").to_numpy()
    cells = [c for line in (tmp_path / "p6.csv").read_text().splitlines()[1:]
             for c in line.split(",")]
    # each cell is the full value printed with %.6g: at most 6 significant digits
    expected = [f"{x:.6g}" for x in full.ravel()]
    assert cells == expected


@pytest.mark.parametrize("bad", ["0", "18", "six", "2.5"])
def test_precision_outside_1_to_17_is_a_usage_error(run_cli, short, tmp_path, bad):
    status, _, err = run_cli("solve", "tripteron", short("tripteron"), "--out",
                             tmp_path / "o.csv", "--precision", bad)
    assert status == 2 and "--precision" in err and not (tmp_path / "o.csv").exists()


@pytest.mark.parametrize("model", ["pinocchio", "mujoco"])
def test_state_columns_are_the_engine_tree_state(run_cli, short, tmp_path, model):
    out = tmp_path / "state.csv"
    status, _, err = run_cli("solve", "tripteron", short("tripteron"), "--model", model,
                             "--state", "--out", out)
    assert status == 0, err
    table = pd.read_csv(out)
    cols = list(table.columns)
    n5 = len(COLUMNS["tripteron"])
    assert cols[:n5] == COLUMNS["tripteron"]
    joints = [c[2:] for c in cols[n5:] if c.startswith("q_")]
    assert {"rail_x", "rail_y", "rail_z", "pu_x", "ul_x"} <= set(joints)
    assert cols[n5:] == ([f"q_{j}" for j in joints] + [f"qd_{j}" for j in joints]
                         + [f"qdd_{j}" for j in joints])  # every Tripteron joint has 1 dof
    assert all(is_output_column("tripteron", c) for c in cols[n5:])
    # qd is the time derivative of q and qdd of qd: central differences agree to their
    # truncation error h^2/6 |q'''| (|q'''| <= ~10 on this motion: < 2e-6 at h = 1 ms)
    for lo, hi in (("q", "qd"), ("qd", "qdd")):
        x = table[[f"{lo}_{j}" for j in joints]].to_numpy()
        dx = table[[f"{hi}_{j}" for j in joints]].to_numpy()
        central = (x[2:] - x[:-2]) / (2 * STEP)
        assert np.max(np.abs(central - dx[1:-1])) < 1e-4 * max(1.0, np.max(np.abs(dx)))
    # the sliders are the actuated joints: their rate is the input rate along the rail
    # (rail axes are the world axes in models/tripteron/tripteron.yaml)
    traj = tr.load_trajectory(short("tripteron"))
    assert np.allclose(table[["qd_rail_x", "qd_rail_y", "qd_rail_z"]].to_numpy(), traj.qd,
                       rtol=0, atol=1e-12)


@pytest.mark.parametrize("model", ["pinocchio", "mujoco"])
def test_state_of_the_rps_free_platform_is_a_unit_quaternion(run_cli, short, tmp_path, model):
    out = tmp_path / "state.csv"
    status, _, err = run_cli("solve", "rps", short("rps"), "--model", model, "--state",
                             "--out", out)
    assert status == 0, err
    table = pd.read_csv(out)
    quat = table[[f"q_platform_free_{c}" for c in ("qw", "qx", "qy", "qz")]].to_numpy()
    assert np.max(np.abs(np.linalg.norm(quat, axis=1) - 1.0)) < 1e-12
    for kind in ("qd", "qdd"):
        assert [f"{kind}_platform_free_{c}" for c in ("vx", "vy", "vz", "wx", "wy", "wz")] \
            == [c for c in table.columns if c.startswith(f"{kind}_platform_free_")]


def test_state_with_the_analytical_model_is_refused(run_cli, short, tmp_path):
    out = tmp_path / "o.csv"
    status, _, err = run_cli("solve", "tripteron", short("tripteron"), "--state", "--out", out)
    lines = err.strip().splitlines()
    assert status == 2 and len(lines) == 1 and lines[0].startswith("error: --state: ")
    assert not out.exists()


@pytest.mark.parametrize("model", ["pinocchio", "mujoco"])
def test_report_comes_from_the_same_single_solve(run_cli, short, tmp_path, monkeypatch,
                                                 model):
    from tripteron_rps.engines.mujoco_engine import inverse as mujoco
    from tripteron_rps.engines.pinocchio_engine import inverse as pinocchio

    calls = []
    owner, name = (pinocchio, "solve_detailed") if model == "pinocchio" else (mujoco.Engine,
                                                                              "run")
    original = getattr(owner, name)

    def counted(*args, **kwargs):
        calls.append(1)
        return original(*args, **kwargs)

    monkeypatch.setattr(owner, name, counted)
    path = short("tripteron")
    status, _, err = run_cli("solve", "tripteron", path, "--model", model, "--report",
                             "--out", tmp_path / "r.csv")
    assert status == 0, err
    assert len(calls) == 1
    info = [line for line in err.splitlines() if line.startswith("info: ")]
    assert len(info) == 1 and f"info: {model}: " in info[0] and "cond <= " in info[0]
    assert run_cli("solve", "tripteron", path, "--model", model, "--out",
                   tmp_path / "plain.csv")[0] == 0
    assert (tmp_path / "r.csv").read_text() == (tmp_path / "plain.csv").read_text()


def test_solve_output_reads_back_as_a_trajectory(run_cli, short, tmp_path):
    first = tmp_path / "first.csv"
    assert run_cli("solve", "rps", short("rps"), "--model", "mujoco", "--state", "--out",
                   first)[0] == 0
    again = tmp_path / "again.csv"
    status, _, err = run_cli("solve", "rps", first, "--out", again)
    assert status == 0, err
    # one warning for the ignored output columns (the other one, if any, for the spline fit
    # of the rates a solve output does not carry)
    ignored = [line for line in err.splitlines()
               if line.startswith("warning: ") and "spline" not in line]
    assert len(ignored) == 1, err
    a, b = pd.read_csv(first), pd.read_csv(again)
    inputs = ["t", "d1", "d2", "d3"]
    assert np.array_equal(a[inputs].to_numpy(), b[inputs].to_numpy())  # %.17g round trip


def test_no_progress_bar_when_stderr_is_not_a_terminal(run_cli, short, tmp_path, monkeypatch):
    monkeypatch.setattr(progress, "DELAY", 0.0)
    status, _, err = run_cli("solve", "tripteron", short("tripteron"), "--model", "mujoco",
                             "--out", tmp_path / "o.csv")
    assert status == 0 and "mujoco: closure" not in err and not progress.enabled()


def test_progress_bar_on_a_terminal(run_cli, short, tmp_path, monkeypatch):
    monkeypatch.setattr(progress, "DELAY", 0.0)  # a short solve: show the bar at once
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    status, _, err = run_cli("solve", "tripteron", short("tripteron"), "--model", "mujoco",
                             "--out", tmp_path / "o.csv")
    assert status == 0
    assert "mujoco: closure" in err and "mujoco: wrenches" in err
    assert not progress.enabled()  # the command line restores the library's default (off)


def test_progress_iterate_is_the_identity_when_off():
    samples = range(10)
    assert progress.iterate(samples, "x") is samples
    with progress.bars(True):
        assert list(progress.iterate(samples, "x")) == list(samples)


def test_engines_run_with_one_blas_thread_and_restore_the_limit(short, monkeypatch):
    from tripteron_rps.engines.mujoco_engine import inverse as mujoco

    def blas_threads():
        return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

    seen = []
    original = mujoco.solve_with_report  # what `solve` calls on each chunk

    def spy(*args, **kwargs):
        seen.append(blas_threads())
        return original(*args, **kwargs)

    monkeypatch.setattr(mujoco, "solve_with_report", spy)
    before = blas_threads()
    tr.solve(tr.load_params("tripteron"), tr.load_trajectory(short("tripteron")),
             model="mujoco")
    assert seen and seen[0] and set(seen[0]) == {1}
    assert blas_threads() == before
