"""The researcher's workflow, as docs/validating-your-model.md tells it, run as a user would.

The doc's files (``# file: NAME`` blocks) are written into a folder outside the checkout and its
``sh`` commands are run there with subprocess (``tripteron-rps`` is the CLI module), each with
the exit status the doc states: an exact table and a Python model pass (exit 0); one actuator
column off by 1e-3 relative fails (exit 1). Then the report's LaTeX table is checked against
results.csv, and bad tables give one located error line (exit 2).
"""

from __future__ import annotations

import csv
import io
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from validate.__main__ import main
from validate.compare import compare_partial
from validate.gates import load_tiers
from validate.report import read_results

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "validating-your-model.md"
BLOCK = re.compile(r"^```(\w+)\n(.*?)^```", re.S | re.M)


def _doc():
    files, commands = {}, []
    for lang, body in BLOCK.findall(DOC.read_text()):
        first = body.splitlines()[0]
        if first.startswith("# file: "):
            files[first.removeprefix("# file: ").strip()] = body
        elif lang == "sh":
            for line in body.splitlines():
                cmd, _, status = line.partition("# -> exit ")
                if cmd.strip():
                    commands.append((cmd.strip(), int(status)))
    return files, commands


def _argv(cmd):
    words = shlex.split(cmd)
    head = {"tripteron-rps": [sys.executable, "-m", "tripteron_rps.cli"],
            "python": [sys.executable]}[words[0]]
    return head + words[1:]


@pytest.fixture(scope="module")
def worked(tmp_path_factory):
    """Run the worked example in a fresh folder outside the checkout."""
    folder = tmp_path_factory.mktemp("researcher")
    assert not folder.resolve().is_relative_to(ROOT)
    files, commands = _doc()
    for name, body in files.items():
        (folder / name).write_text(body)
    env = dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1")
    runs = [(cmd, expected, subprocess.run(_argv(cmd), cwd=folder, env=env, capture_output=True,
                                           text=True, timeout=300))
            for cmd, expected in commands]
    return folder, runs


def test_the_docs_commands_exit_as_documented(worked):
    _, runs = worked
    assert len(runs) == 5
    for cmd, expected, proc in runs:
        assert proc.returncode == expected, (cmd, proc.stderr)
        assert "Traceback" not in proc.stderr, proc.stderr


def test_python_model_and_table_are_compared_on_what_they_provide(worked):
    """`mine` gives act and pu_*, `matlab` act and ul_*: each is compared with Pinocchio on its
    own groups and with the other on act only, the one group both have; all at round-off."""
    folder, _ = worked
    df = read_results((folder / "report" / "results.csv").read_text())
    got = {(r.model_a, r.model_b): list(g.quantity) for (r), g in
           [(g.iloc[0], g) for _, g in df.groupby(["model_a", "model_b"], sort=False)]}
    assert got == {("mine", "pinocchio"): ["act", "pu_force", "pu_moment"],
                   ("matlab", "pinocchio"): ["act", "ul_force", "ul_moment"],
                   ("matlab", "mine"): ["act"]}
    assert df.passed.all() and (df.tol == 1e-10).all()
    # 15 significant digits (MATLAB's) of forces of O(100 N): rounding ~1e-13 N, below the gate
    assert df.rmse.max() < 1e-12
    readme = (folder / "report" / "README.md").read_text()
    assert "| mine | `my_model:solve` (Python) | ul_force, ul_moment, le_force, le_moment" in readme
    assert "| matlab | `matlab.csv` (table) | pu_force, pu_moment, le_force, le_moment" in readme
    kept = pd.read_csv(folder / "report" / "data" / "short" / "mine.csv")
    assert list(kept.columns[:4]) == ["t", "act_x", "act_y", "act_z"] and len(kept.columns) == 22
    assert (folder / "report" / "plots" / "short.pdf").read_bytes()[:5] == b"%PDF-"


def test_one_column_off_by_a_thousandth_fails_that_group_only(worked):
    """act_y x 1.001: the act row fails with RMSE = 1e-3 * rms(act_y) / sqrt(3) (one column of
    three), the ul groups (untouched) still pass."""
    folder, _ = worked
    df = read_results((folder / "report_off" / "results.csv").read_text())
    by_q = {r.quantity: r for r in df.itertuples()}
    act_y = pd.read_csv(folder / "reference.csv").act_y.to_numpy()
    expected = 1e-3 * np.sqrt(np.mean(act_y**2) / 3)
    assert not by_q["act"].passed and by_q["act"].rmse == pytest.approx(expected, rel=1e-3)
    assert by_q["ul_force"].passed and by_q["ul_moment"].passed


def _latex_rows(tabular):
    body = tabular.split("\\midrule")[-1].split("\\bottomrule")[0]
    return [r.strip() for r in body.split("\\\\") if r.strip() and r.strip() != "\\addlinespace"]


def test_latex_table_structure_and_figures(worked):
    """Balanced environments, booktabs/siunitx commands only, one row per model pair in each
    of the two tabulars (RMSE, max abs), each figure the results.csv figure as printed."""
    folder, _ = worked
    tex = (folder / "report" / "tables" / "tripteron.tex").read_text()
    stack = []
    for kind, env in re.findall(r"\\(begin|end)\{(\w+)\}", tex):
        if kind == "begin":
            stack.append(env)
        else:
            assert stack.pop() == env
    assert not stack
    allowed = {"begin", "end", "centering", "caption", "label", "toprule", "midrule",
               "bottomrule", "addlinespace", "multicolumn", "num", "si", "newton", "metre",
               "dagger", "medskip", "usepackage"}
    assert set(re.findall(r"\\([A-Za-z]+)", tex)) <= allowed
    rows = list(csv.DictReader(io.StringIO((folder / "report" / "results.csv").read_text())))
    pairs = list(dict.fromkeys((r["model_a"], r["model_b"]) for r in rows))
    tabulars = re.findall(r"\\begin\{tabular\}.*?\\end\{tabular\}", tex, re.S)
    assert len(tabulars) == 2
    header = tabulars[0].split("\\midrule")[1]
    quantities = [q.split(" [")[0].strip().replace("\\_", "_") for q in header.split("&")[2:]]
    assert quantities == ["act", "pu_force", "pu_moment", "ul_force", "ul_moment"]
    cells = {(r["model_a"], r["model_b"], r["quantity"]): r for r in rows}
    for tabular, column in zip(tabulars, ("rmse", "max_abs"), strict=True):
        lines = _latex_rows(tabular)
        assert len(lines) == len(pairs)
        for line, (a, b) in zip(lines, pairs, strict=True):
            fields = [f.strip() for f in line.split("&")]
            assert fields[1] == f"{a} vs {b}"
            for q, field in zip(quantities, fields[2:], strict=True):
                row = cells.get((a, b, q))
                assert field == ("--" if row is None else f"\\num{{{row[column]}}}"), (a, b, q)


SHORT = """mechanism = "tripteron"
[time]
start = 0.0
stop = 0.02
step = 0.002
[motion]
X = "0.7 + 0.1*sin(4*t)"
Y = "0.4"
Z = "0.2"
"""


def _bad(tmp_path, capsys, monkeypatch, text=None, extra=()):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.toml").write_text(SHORT)
    if text is not None:
        (tmp_path / "m.csv").write_text(text)
    status = main(["s.toml", "--reports", "r", "--no-checks", "--jobs", "1", "--models",
                   "analytic,m", *(extra or ["--table", "m=m.csv"])])
    err = capsys.readouterr().err
    assert status == 2 and not (tmp_path / "r").exists(), err
    return [line for line in err.splitlines() if line.startswith("error: ")][0]


T = [f"{0.002 * k!r}" for k in range(11)]


@pytest.mark.parametrize(("text", "where", "what"), [
    ("t,act_x,act_w,act_z\n" + "".join(f"{t},1,2,3\n" for t in T), "m.csv:1",
     "unknown column 'act_w' (column 3)"),
    ("t,act_x,act_y\n" + "".join(f"{t},1,2\n" for t in T), "m.csv:1", "act_z"),
    ("t,act_x,act_y,act_z\n" + "".join(f"{t},1,2,3\n" for t in T[:-1]), "m.csv:11",
     "10 samples, the trajectory s.toml has 11"),
    ("t,act_x,act_y,act_z\n" + "".join(f"{t},1,2,3\n" for t in [*T[:5], "0.0100001", *T[6:]]),
     "m.csv:7", "t = 0.0100001 s at sample 5"),
    ("t,act_x,act_y,act_z\n" + "".join(f"{t},1,x,3\n" for t in T), "m.csv:2",
     "column act_y: 'x' is not a number"),
    (",t,act_x,act_y,act_z\n" + "".join(f"{k},{t},1,2,3\n" for k, t in enumerate(T)), "m.csv:1",
     "column 1 of model m has no name (an index column?"),
])
def test_a_bad_table_is_one_located_error(tmp_path, capsys, monkeypatch, text, where, what):
    line = _bad(tmp_path, capsys, monkeypatch, text)
    assert line.startswith(f"error: {where}: ") and what in line, line


def test_a_model_that_raises_names_its_file_and_line(tmp_path, capsys, monkeypatch):
    (tmp_path / "broken.py").write_text("def solve(params, traj):\n    return 1 / 0\n")
    line = _bad(tmp_path, capsys, monkeypatch, extra=["--model", "m=broken:solve"])
    assert "broken.py:2: model m (broken:solve): raised ZeroDivisionError" in line, line
    line = _bad(tmp_path, capsys, monkeypatch, extra=["--model", "m=absent:solve"])
    assert "no module 'absent'" in line, line


def test_relative_gate_of_mechanism_folders():
    """Section-9 gate: 1e-10 x max(1, max |x|). Forces of 1e4 N differing by 1e-7 N (1e-11
    relative) pass; by 1e-5 N (1e-9 relative) fail; a small group keeps the 1e-10 floor."""
    columns = ["t", "act_j1", "j1_fx"]
    groups = {"act": ["act_j1"], "joint_force": ["j1_fx"]}
    a = np.array([[0.0, 1e4, 0.5], [1.0, -1e4, 0.5]])
    for delta, ok in ((1e-7, True), (1e-5, False)):
        b = a + np.array([0.0, delta, 5e-11])
        rows = compare_partial("five_bar", "x", {"p": a, "m": b}, None, [("p", "m")],
                               load_tiers(), columns=columns, groups=groups, relative=1e-10)
        assert [r["passed"] for r in rows] == [ok, True]
        assert rows[0]["tol"] == pytest.approx(1e-6 + 1e-10 * delta) and rows[1]["tol"] == 1e-10


def test_params_file_replaces_the_catalogues(tmp_path, capsys, monkeypatch):
    """A table of the catalogue's Tripteron agrees with the analytical model run on the
    catalogue's parameters, and fails on `act` against one run with --params of a 1 % heavier
    end-effector (7.5 g: ~0.07 N of gravity on act_z, far above round-off)."""
    from tripteron_rps import TRIPTERON_COLUMNS, load_params, load_trajectory, solve

    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.toml").write_text(SHORT)
    table = solve(load_params("tripteron"), load_trajectory("s.toml"))
    table[["t", "act_x", "act_y", "act_z"]].to_csv("m.csv", index=False, float_format="%.17g")
    yaml = (ROOT / "models" / "tripteron" / "tripteron.yaml").read_text()
    assert "mass: {value: 0.75, unit: kg" in yaml and len(TRIPTERON_COLUMNS) == 61
    (tmp_path / "heavy.yaml").write_text(yaml.replace("mass: {value: 0.75, unit: kg",
                                                      "mass: {value: 0.7575, unit: kg"))
    args = ["s.toml", "--no-checks", "--jobs", "1", "--models", "analytic,m", "--table", "m=m.csv"]
    assert main([*args, "--reports", "same"]) == 0
    assert main([*args, "--reports", "heavy", "--params", "heavy.yaml"]) == 1
    df = read_results((tmp_path / "heavy" / "results.csv").read_text())
    assert list(df.quantity) == ["act"] and 0.01 < df.max_abs[0] < 0.2
    capsys.readouterr()
    (tmp_path / "rps.yaml").write_text((ROOT / "models" / "rps" / "rps.yaml").read_text())
    assert main([*args, "--reports", "x", "--params", "rps.yaml"]) == 2
    assert ("error: rps.yaml: parameters for 'rps' (--params), the trajectory s.toml is for "
            "'tripteron'") in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["--help"], ["solve", "--help"], ["validate", "--help"]])
def test_help_points_only_at_files_in_the_repository(argv, capsys):
    from tripteron_rps.cli import main as cli

    with pytest.raises(SystemExit) as exc:
        cli(argv)
    out = capsys.readouterr().out
    assert exc.value.code == 0 and "usage: tripteron-rps" in out
    assert "shared" not in out and "ARCHITECTURE" not in out
    for path in re.findall(r"docs/[\w.-]+\.md", out.replace("\n", "")):
        assert (ROOT / path).is_file(), path


def test_progress_bar_only_on_a_terminal(monkeypatch):
    """Under pytest stderr is captured (not a terminal): no bar. Forced on, tqdm draws the steps
    on stderr; closing removes it."""
    from validate import progress

    assert not progress.enabled()
    off = progress.bar(3, "case")
    off.step("analytic")
    assert off._bar is None
    buf = io.StringIO()
    monkeypatch.setattr(sys, "stderr", buf)
    on = progress.bar(2, "case", on=True)
    on.step("analytic")
    on.close()
    assert "case" in buf.getvalue() and "1/2" in buf.getvalue()
