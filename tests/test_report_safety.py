"""The user's files are sacred: the reports folder, `solve --out`, and processes of a run.

* `python -m validate --reports DIR` writes only into a folder it owns (missing, empty, or
  holding its marker and only the files the marker lists); anything else is refused with one
  `error:` line and exit 2 before a file is touched.
* The swap of a finished report is atomic: a process killed (SIGKILL) at any instant leaves
  the old report or the new one, complete; the next run removes its own leftovers and repairs
  an interrupted two-rename swap. One run at a time holds the folder's lock.
* `--jobs` workers die with the harness, even when it is killed by SIGKILL.
* `solve --out` is never an input, writes through a symbolic link, respects the umask, and
  leaves no temporary file when interrupted.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pandas as pd
import pytest
from tripteron_cases import SHORT_EQ71_TOML

from tripteron_rps import cli, output
from validate import reportdir
from validate.__main__ import main
from validate.reportdir import MARKER, ReportsFolder

ROOT = Path(__file__).resolve().parent.parent
SHORT = SHORT_EQ71_TOML
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}


def _tree(folder):
    """Every path below `folder` with its bytes (None for folders)."""
    folder = Path(folder)
    return {p.relative_to(folder).as_posix(): (None if p.is_dir() else p.read_bytes())
            for p in sorted(folder.rglob("*"))}


def _report(folder, tag):
    """Write a fake finished report (three files and a plot) tagged `tag` into `folder`."""
    (folder / "plots").mkdir(exist_ok=True)
    for name in ("results.csv", "README.md", "versions.json", "plots/a.png"):
        (folder / name).write_text(f"{tag} {name}\n")


def _owned(tmp_path, tag="old"):
    """A reports folder holding a complete report of the harness tagged `tag`."""
    folder = ReportsFolder(tmp_path / "r")
    with folder.session() as staging:
        _report(staging, tag)
        folder.commit()
    return tmp_path / "r"


def _complete(folder, tag):
    """The folder holds exactly the report tagged `tag` (marker, its four files, bench.md?)."""
    tree = _tree(folder)
    files = {k: v for k, v in tree.items() if v is not None and k not in (MARKER, "bench.md")}
    assert files == {n: f"{tag} {n}\n".encode() for n in
                     ("results.csv", "README.md", "versions.json", "plots/a.png")}, tree
    assert set(reportdir.read_manifest(folder)) >= set(files)


def _leftovers(parent):
    return [p.name for p in Path(parent).iterdir() if ".tripteron-rps" in p.name]


@pytest.mark.parametrize("case", ["foreign", "checkout", "file", "unwritable"])
def test_a_folder_the_harness_does_not_own_is_refused_untouched(case, tmp_path, capsys):
    """Foreign files, the repository root, an existing regular file and a place that cannot
    be created: exit 2 with one error line, before any case runs, every byte unchanged."""
    traj = tmp_path / "short.toml"
    traj.write_text(SHORT)
    target = {"foreign": tmp_path / "mine", "checkout": ROOT, "file": tmp_path / "notes.txt",
              "unwritable": Path("/proc/tripteron-rps-test/r")}[case]
    if case == "foreign":
        target.mkdir()
        (target / "thesis.tex").write_text("years of work\n")
        (target / "results.csv").write_text("my own results\n")
    if case == "file":
        target.write_text("a file, not a folder\n")
    watched = ROOT if case == "checkout" else tmp_path
    before = sorted(os.listdir(watched))
    inside = _tree(target) if target.is_dir() and case != "checkout" else None
    assert main([str(traj), "--reports", str(target), "--jobs", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {target}: "), err
    assert sorted(os.listdir(watched)) == before
    if inside is not None:
        assert _tree(target) == inside
    if case == "file":
        assert target.read_text() == "a file, not a folder\n"


def test_an_owned_folder_is_replaced_and_bench_md_carried_over(tmp_path):
    """A folder with the marker: the new report replaces the old one whole; bench.md (written
    by `make bench`, not by a validate run) survives; files the new report lacks are gone."""
    reports = _owned(tmp_path, "old")
    (reports / "bench.md").write_text("timings\n")
    (reports / "plots" / "a.png").unlink()
    folder = ReportsFolder(reports)
    with folder.session() as staging:
        _report(staging, "new")
        (staging / "plots" / "a.png").unlink()
        (staging / "plots" / "b.png").write_text("new plot\n")
        folder.commit()
    assert (reports / "bench.md").read_text() == "timings\n"
    assert (reports / "plots" / "b.png").read_text() == "new plot\n"
    assert not (reports / "plots" / "a.png").exists()
    assert reportdir.read_manifest(reports) == {"results.csv", "README.md", "versions.json",
                                                "plots/b.png", "bench.md"}
    assert _leftovers(tmp_path) == [".r.tripteron-rps.lock"]


def test_a_file_added_to_an_owned_folder_makes_it_foreign(tmp_path):
    """The marker lists what the harness wrote: a user's file dropped in later is not ours."""
    reports = _owned(tmp_path)
    (reports / "plots" / "my_figure.svg").write_text("<svg/>")
    before = _tree(reports)
    with pytest.raises(reportdir.InputError, match="plots/my_figure.svg"):
        with ReportsFolder(reports).session():
            pass
    assert _tree(reports) == before


def test_a_symlinked_reports_folder_stays_a_link(tmp_path):
    reports = _owned(tmp_path, "old")
    link = tmp_path / "link"
    link.symlink_to(reports)
    folder = ReportsFolder(link)
    with folder.session() as staging:
        _report(staging, "new")
        folder.commit()
    assert link.is_symlink() and os.path.realpath(link) == str(reports)
    _complete(reports, "new")


def test_the_fallback_swap_interrupted_between_its_renames_is_repaired(tmp_path, monkeypatch):
    """Without renameat2 the swap is two renames; an exception after the first leaves the
    folder missing and the old report in a marked sibling, which the next run renames back."""
    reports = _owned(tmp_path, "old")
    monkeypatch.setattr(reportdir, "_exchange", lambda a, b: False)
    real_rename = os.rename
    calls = []

    def rename(a, b):
        calls.append(b)
        if len(calls) == 2:
            raise OSError("disk on fire")
        real_rename(a, b)

    monkeypatch.setattr(reportdir.os, "rename", rename)
    folder = ReportsFolder(reports)
    with pytest.raises(OSError, match="disk on fire"), folder.session() as staging:
        _report(staging, "new")
        folder.commit()
    monkeypatch.setattr(reportdir.os, "rename", real_rename)
    assert not reports.exists() and any("-old-" in n for n in _leftovers(tmp_path))
    with ReportsFolder(reports).session():
        pass  # recovery happens on entry
    _complete(reports, "old")
    assert _leftovers(tmp_path) == [".r.tripteron-rps.lock"]


KILLER = """
import os, signal, sys
from validate import reportdir
from validate.reportdir import ReportsFolder
mode, path = sys.argv[1], sys.argv[2]
die = lambda *a: os.kill(os.getpid(), signal.SIGKILL)
folder = ReportsFolder(path)
with folder.session() as staging:
    (staging / "plots").mkdir()
    (staging / "results.csv").write_text("new results.csv\\n")
    if mode == "writing":
        die()
    for name in ("README.md", "versions.json", "plots/a.png"):
        (staging / name).write_text(f"new {name}\\n")
    if mode == "between-renames":
        reportdir._exchange = lambda a, b: False
        real = os.rename
        calls = []
        def rename(a, b):
            calls.append(b)
            if len(calls) == 2:
                die()
            real(a, b)
        reportdir.os.rename = rename
    if mode == "after-exchange":
        reportdir._remove = die
    folder.commit()
"""


@pytest.mark.parametrize("mode,survivor", [("writing", "old"), ("between-renames", "old"),
                                           ("after-exchange", "new")])
def test_sigkill_during_a_run_leaves_a_complete_report(mode, survivor, tmp_path):
    """SIGKILL while the staging folder is written, between the fallback's two renames, and
    after the exchange before the old report is removed: after the next run's recovery the
    folder holds one complete report (old or new) and no leftovers remain."""
    reports = _owned(tmp_path, "old")
    proc = subprocess.run([sys.executable, "-c", KILLER, mode, str(reports)], env=ENV,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert len(_leftovers(tmp_path)) >= 2  # the lock and marked siblings
    with ReportsFolder(reports).session():
        pass
    _complete(reports, survivor)
    assert _leftovers(tmp_path) == [".r.tripteron-rps.lock"]


def test_a_second_run_on_the_same_folder_is_refused(tmp_path):
    """The lock: while one run holds the folder, another gets an error and touches nothing."""
    reports = _owned(tmp_path)
    before = _tree(reports)
    with ReportsFolder(reports).session():
        with pytest.raises(reportdir.InputError, match="another run is writing"):
            with ReportsFolder(reports).session():
                pass
    assert _tree(reports) == before


def _children(pid):
    """Pids whose parent is `pid` (from /proc)."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry.name))
    return out


def _gone(workers, seconds):
    deadline = time.monotonic() + seconds
    while any(map(_alive, workers)) and time.monotonic() < deadline:
        time.sleep(0.1)
    return not any(map(_alive, workers))


def _alive(pid):
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _start(trajs, reports):
    """`python -m validate --jobs 2` in the background, once its two workers run."""
    proc = subprocess.Popen([sys.executable, "-m", "validate", *map(str, trajs), "--reports",
                             str(reports), "--jobs", "2"], env=ENV, cwd=reports.parent,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while len(workers := _children(proc.pid)) < 2 and time.monotonic() < deadline:
        time.sleep(0.1)
    assert len(workers) >= 2, "the pool did not start"
    time.sleep(0.5)
    return proc, workers


def _gone(workers, seconds=10.0):
    deadline = time.monotonic() + seconds
    while any(map(_alive, workers)) and time.monotonic() < deadline:
        time.sleep(0.1)
    return not any(map(_alive, workers))


def _trajectories(tmp_path):
    out = []
    for name in ("a", "b"):
        out.append(tmp_path / f"{name}.toml")
        out[-1].write_text(SHORT.replace("stop = 0.2", "stop = 2.0"))
    return out


def test_sigterm_ends_the_run_and_its_workers_cleanly(tmp_path, capsys):
    """SIGTERM while `--jobs 2` cases run: one error line, exit 143, the workers ended and the
    staging folder removed (the handler turns SIGTERM into an exception; finally-blocks run)."""
    workers = []

    def terminate_once_the_pool_runs():
        deadline = time.monotonic() + 60
        while len(_children(os.getpid())) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        workers.extend(_children(os.getpid()))
        time.sleep(0.3)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=terminate_once_the_pool_runs, daemon=True).start()
    status = main([*map(str, _trajectories(tmp_path)), "--reports", str(tmp_path / "r"),
                   "--jobs", "2"])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 143 and err[-1].startswith("error: interrupted"), err
    assert len(workers) >= 2 and _gone(workers, 5.0), "workers outlived a terminated run"
    assert _leftovers(tmp_path) == [".r.tripteron-rps.lock"] and not (tmp_path / "r").exists()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_workers_die_when_the_harness_is_killed(tmp_path):
    """SIGKILL of `python -m validate --jobs 2`: its pool workers end within seconds (the
    kernel, PR_SET_PDEATHSIG), and the staging folder it left is reclaimed by the next run."""
    reports = tmp_path / "r"
    proc = subprocess.Popen([sys.executable, "-m", "validate", *map(str, _trajectories(tmp_path)),
                             "--reports", str(reports), "--jobs", "2"], env=ENV, cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while len(workers := _children(proc.pid)) < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert len(workers) >= 2, "the pool did not start"
        time.sleep(0.5)
        proc.kill()
        proc.wait()
        assert _gone(workers, 10.0), "workers outlived the killed harness"
    finally:
        proc.kill()
    assert any("-new-" in n for n in _leftovers(tmp_path))
    with ReportsFolder(reports).session():
        pass
    assert _leftovers(tmp_path) == [".r.tripteron-rps.lock"]


def test_trajectories_with_one_stem_are_refused(tmp_path, capsys):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    for d in ("a", "b"):
        (tmp_path / d / "eq71.toml").write_text(SHORT)
    assert main([str(tmp_path / "a" / "eq71.toml"), str(tmp_path / "b" / "eq71.toml"),
                 "--reports", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert str(tmp_path / "a" / "eq71.toml") in err and str(tmp_path / "b" / "eq71.toml") in err
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("spec,message", [
    ("garbage", "expected MODEL:FIELD=FACTOR"),
    ("nosuchmodel:ee_mass=100", "unknown model 'nosuchmodel'"),
    ("analytic:no_such_field=2", "no field 'no_such_field'"),
    ("analytic:ee_mass=abc", "not a finite number"),
    ("analytic:mechanism=2", "'mechanism' is not a number"),
])
def test_bad_perturb_is_one_error_line_and_exit_2(spec, message, tmp_path, capsys):
    assert main(["--reports", str(tmp_path / "r"), "--perturb", spec]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and message in err[0], err
    assert not (tmp_path / "r").exists()


# solve --out


@pytest.fixture
def traj(tmp_path):
    path = tmp_path / "short.toml"
    path.write_text(SHORT)
    return path


def test_out_equal_to_an_input_is_refused(traj, tmp_path, capsys):
    """The trajectory itself, a link to it, a hard link to it, the parameter file."""
    params = tmp_path / "p.yaml"
    params.write_bytes((ROOT / "models" / "tripteron" / "tripteron.yaml").read_bytes())
    (tmp_path / "soft.toml").symlink_to(traj)
    os.link(traj, tmp_path / "hard.toml")
    before = traj.read_bytes(), params.read_bytes()
    for out in (traj, tmp_path / "soft.toml", tmp_path / "hard.toml", params):
        assert cli.main(["solve", "tripteron", str(traj), "--params", str(params),
                         "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"error: {out}: is the input file") and err.count("\n") == 1
    assert (traj.read_bytes(), params.read_bytes()) == before


def test_out_through_a_symlink_replaces_its_target(traj, tmp_path):
    target = tmp_path / "data" / "results.csv"
    target.parent.mkdir()
    target.write_text("old\n")
    link = tmp_path / "latest.csv"
    link.symlink_to(target)
    assert cli.main(["solve", "tripteron", str(traj), "--out", str(link)]) == 0
    assert link.is_symlink() and target.read_text().startswith("t,X,Y,Z,act_x")


@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002])
def test_out_respects_the_umask(mask, tmp_path):
    previous = os.umask(mask)
    try:
        output.write_table(pd.DataFrame({"t": [0.0]}), tmp_path / "o.csv")
    finally:
        os.umask(previous)
    assert (tmp_path / "o.csv").stat().st_mode & 0o777 == 0o666 & ~mask


def test_an_interrupted_write_leaves_no_temporary_file(tmp_path, monkeypatch):
    """SIGTERM inside `sigterm_raises` is an exception, and `write_table` removes its
    temporary file on any exception: the old output stays, nothing else is left."""
    out = tmp_path / "o.csv"
    out.write_text("old\n")

    def killed(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGTERM)

    monkeypatch.setattr(pd.DataFrame, "to_csv", killed)
    with pytest.raises(output.Terminated), output.sigterm_raises():
        output.write_table(pd.DataFrame({"t": [0.0]}), out)
    assert sorted(os.listdir(tmp_path)) == ["o.csv"] and out.read_text() == "old\n"
    assert signal.getsignal(signal.SIGTERM) is not output._raise_terminated  # restored


def test_marker_manifest_is_json_listing_the_files(tmp_path):
    reports = _owned(tmp_path)
    data = json.loads((reports / MARKER).read_text())
    assert sorted(data["files"]) == ["README.md", "plots/a.png", "results.csv", "versions.json"]
