"""The harness: the gate fails when a model is wrong, bad input leaves reports intact, and the
committed reports are current (`python -m validate --check`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from tripteron_cases import SHORT_EQ71_TOML

from validate.__main__ import main
from validate.compare import compare_tables
from validate.gates import load_tiers
from validate.perturb import perturbed
from validate.report import read_results, render_readme, results_csv, results_frame
from validate.reportdir import MARKER

ROOT = Path(__file__).resolve().parent.parent
SHORT = SHORT_EQ71_TOML


@pytest.fixture
def short(tmp_path):
    path = tmp_path / "short_eq71.toml"
    path.write_text(SHORT)
    return path


def test_unchanged_models_pass(short, tmp_path, capsys):
    assert main([str(short), "--reports", str(tmp_path / "r"), "--jobs", "1"]) == 0
    text = (tmp_path / "r" / "results.csv").read_text()
    df = read_results(text)
    assert df.passed.all() and (tmp_path / "r" / "plots" / "short_eq71.png").is_file()
    # the README is exactly what the CSV renders to
    import json
    env = json.loads((tmp_path / "r" / "versions.json").read_text())
    assert (tmp_path / "r" / "README.md").read_text() == render_readme(text, env)


def test_gate_fails_when_the_analytical_ee_mass_is_off_by_one_percent(short, tmp_path, capsys):
    """1 % of m_EE = 7.5 g changes the actuator forces by ~0.07 N (gravity and inertia), far
    above the round-off tier: every row comparing the analytical model on `act` must fail, and
    so must the exact forward check that feeds those forces to Pinocchio."""
    status = main([str(short), "--reports", str(tmp_path / "r"), "--jobs", "1",
                   "--perturb", "analytic:ee_mass=1.01"])
    err = capsys.readouterr().err
    assert status == 1
    for pair in ("analytic vs pinocchio act", "analytic vs mujoco act"):
        assert f"FAIL tripteron/short_eq71 {pair}" in err, err
    assert "FAIL tripteron/short_eq71 pinocchio vs mujoco" not in err  # the engines still agree
    assert "FAIL tripteron/short_eq71 pinocchio vs - forward_acc" in err
    df = read_results((tmp_path / "r" / "results.csv").read_text())
    bad = df[~df.passed]
    pairs = bad[bad.model_b != "-"]
    assert set(pairs.model_a) == {"analytic"} and "act" in set(pairs.quantity)
    # the engines' own energy balance is untouched by the analytical model's parameters
    assert not ((bad.quantity == "energy") & (bad.model_a != "analytic")).any()


def test_bad_input_runs_the_rest_and_leaves_reports_intact(short, tmp_path, capsys):
    reports = tmp_path / "r"
    reports.mkdir()
    (reports / "results.csv").write_text("previous\n")
    (reports / MARKER).write_text('{"files": ["results.csv"]}\n')  # a report of the harness
    bad = tmp_path / "unreachable.toml"
    bad.write_text(SHORT.replace('X = "0.7 + 0.1*sin(4*t)"', 'X = "0.7 - 3*t"'))
    status = main([str(bad), str(short), "--reports", str(reports), "--jobs", "2"])
    err = capsys.readouterr().err
    assert status == 2
    assert f"error: {bad}: t=" in err and "limb " in err
    assert "tripteron/short_eq71" in err  # the good case still ran (progress line)
    assert (reports / "results.csv").read_text() == "previous\n"
    assert sorted(p.name for p in reports.iterdir()) == [MARKER, "results.csv"]


def test_pose_sign_is_not_an_error():
    """q and -q are one rotation: a table with the opposite quaternion sign agrees exactly."""
    from tripteron_rps.columns import RPS_COLUMNS
    rng = np.random.default_rng(7)
    a = rng.normal(size=(5, len(RPS_COLUMNS)))
    b = a.copy()
    b[:, 7:11] *= -1
    tables = {m: a for m in ("analytic", "pinocchio")} | {"mujoco": b}
    rows = compare_tables("rps", "x", tables, load_tiers())
    pose = [r for r in rows if r["quantity"] == "pose"]
    assert all(r["max_abs"] == 0.0 for r in pose)


def test_results_are_sorted_and_formatted():
    from tripteron_rps.columns import RPS_COLUMNS
    rows = compare_tables("rps", "x", {m: np.zeros((3, len(RPS_COLUMNS))) for m in
                                       ("analytic", "pinocchio", "mujoco")}, load_tiers())
    text = results_csv(results_frame(rows[::-1]))
    lines = text.splitlines()
    assert lines[0] == ("mechanism,trajectory,model_a,model_b,quantity,n_samples,rmse,max_abs,"
                        "tol,passed")
    assert lines[1] == "rps,x,analytic,pinocchio,act,3,0.000e+00,0.000e+00,1.000e-10,True"


def test_perturbed_scales_nested_fields():
    from tripteron_rps import load_params
    p = load_params("tripteron")
    q = perturbed(p, {"ee_mass": 1.01, "upper.mass": 2.0})
    assert q.ee_mass == pytest.approx(0.7575) and q.upper.mass == 4.0 and p.upper.mass == 2.0


def test_committed_reports_are_current(capsys):
    """`python -m validate --check`: re-runs the catalogue and compares with reports/."""
    status = main(["--check", "--reports", str(ROOT / "reports")])
    err = capsys.readouterr().err
    assert status == 0, err


def test_parallel_jobs_give_identical_reports(short, tmp_path, capsys):
    """`--jobs 2` runs cases in separate processes; the reports are the same bytes as `--jobs 1`."""
    rps = tmp_path / "rps_short.toml"
    rps.write_text('mechanism = "rps"\n[time]\nstart = 0.0\nstop = 0.1\nstep = 0.005\n[motion]\n'
                   'd1 = "0.3 + 0.01*sin(2*pi*t)"\nd2 = "0.3"\nd3 = "0.3 - 0.01*t"\n')
    for jobs in ("1", "2"):
        assert main([str(short), str(rps), "--reports", str(tmp_path / jobs), "--jobs", jobs]) == 0
    for name in ("results.csv", "README.md", "plots/short_eq71.png", "plots/rps_short.png"):
        assert (tmp_path / "1" / name).read_bytes() == (tmp_path / "2" / name).read_bytes(), name
