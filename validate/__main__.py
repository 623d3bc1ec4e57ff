"""`python -m validate [TRAJECTORY ...] [--reports DIR] [--check] [--jobs N]`.

Also `tripteron-rps validate` (the same harness). Your own models: `--model module:function`,
`--table NAME=FILE.csv`, `--models a,b`, `--params`, `--keep-tables`, `--no-checks`
(docs/validating-your-model.md; the columns: docs/columns.md). Paths are relative to the folder
it is run in.

Exit status: 0 every gate holds, 1 a gate fails (the failing rows are printed), 2 bad input
(a trajectory that cannot be read, reached or solved; its error is printed, the other cases
still run, and nothing is moved into the reports folder; a bad option or a reports folder the
harness does not own is refused before anything runs). The reports folder's rules (ownership
marker, atomic swap, lock) are `validate.reportdir`'s.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tripteron_rps.errors import TripteronRpsError
from tripteron_rps.output import Terminated, sigterm_raises

from . import latex, options, progress
from .gates import load_tiers, tier_of
from .generic import is_generic
from .report import read_results, render_readme, results_frame, versions, write_reports
from .reportdir import ReportsFolder
from .runner import (
    ENGINES,
    CaseResult,
    drift_result_rows,
    drift_task,
    forward_part,
    internal_error,
    parse_perturbations,
    replay_windows,
    run_case,
    worker_init,
)

ROOT = Path(__file__).resolve().parent.parent
TRAJECTORIES = Path(__file__).resolve().parent / "trajectories"
REPORTS = ROOT / "reports"
NOISE = 1e-12  # figures below this are round-off noise, not staleness (docs/architecture.md s. 4)
ROUNDOFF_TIERS = {"roundoff", "energy", "forward_exact"}
# Other figures (soft constraints, simulation drift) are stale when they move by more than this
# fraction: the simulations amplify round-off (the mechanisms are open-loop unstable under
# prescribed forces), so a change in the last printed digit is not a change of the physics.
FIGURE_RTOL = 1e-2
CHUNK = 10  # replay windows per part of `--jobs` (5 s of trajectory)


def _parser(prog="python -m validate"):
    p = argparse.ArgumentParser(prog=prog, description="Compare every model of each trajectory "
                                "(analytical, Pinocchio, MuJoCo and your own) and gate them; "
                                "exit 0 all gates hold, 1 a gate fails, 2 bad input. Columns, "
                                "signs, frames, units: docs/columns.md.")
    p.add_argument("trajectories", nargs="*", help="trajectory files (default: all in "
                   "validate/trajectories/)")
    p.add_argument("--reports", default=None, help="reports folder (default: reports/ in the "
                   "current folder; in the repository root the committed reports, which only "
                   "the catalogue writes)")
    p.add_argument("--check", action="store_true",
                   help="re-run and fail (exit 1) when the committed reports are stale")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                   help="cases run in parallel processes (default: the number of cores)")
    p.add_argument("--perturb", action="append", default=[], metavar="MODEL:FIELD=FACTOR",
                   help="scale one parameter of one model, e.g. analytic:ee_mass=1.01 "
                   "(shows that a gate fails; repeatable)")
    options.add_arguments(p)
    return p


def _pool(jobs):
    return ProcessPoolExecutor(max_workers=jobs, initializer=worker_init,
                               initargs=(os.getpid(),))


def _tasks(paths, plots_dir, perturbations, opts):
    """Every part of every case: (case index, part key, function, args, kwargs), longest first.

    A case's models, comparison and energy check run as one part, each engine's forward check
    as another, and its windowed replay as parts of at most `CHUNK` windows per engine, so
    that a long trajectory spreads over every worker. A mechanism folder's case, or one without
    checks (``--no-checks``, no analytical model picked), is one part.
    """
    cases, forward, replays = [], [], {"mujoco": [], "pinocchio": []}
    checked = opts.checks and opts.wants("analytic")
    for i, p in enumerate(paths):
        split = checked and not is_generic(p)
        cases.append((i, "case", run_case, (str(p), str(plots_dir), perturbations, not split,
                                             not split), {"options": opts}))
        if not split:
            continue
        forward += [(i, ("forward", e), forward_part, (str(p), perturbations, e),
                     {"params": opts.params}) for e in ENGINES]
        n = replay_windows(p)
        for engine, tasks in replays.items():
            for first in range(0, max(n, 1), CHUNK):
                windows = (first, min(first + CHUNK, n)) if n else None
                tasks.append((i, ("drift", engine, first), drift_task,
                              (str(p), perturbations, engine, windows), {"params": opts.params}))
    return cases + replays["mujoco"] + forward + replays["pinocchio"]


def _run_all(paths, plots_dir, perturbations, jobs, opts=None):
    """Run every part (`--jobs` processes); returns one merged CaseResult per path."""
    opts = opts or options.RunOptions()
    parallel = jobs > 1
    # one bar over the cases; inside a case a bar over its models when parts run one at a time
    bar = progress.bar(len(paths), "cases", progress.enabled() and len(paths) > 1)
    opts = dataclasses.replace(opts, progress=progress.enabled() and not parallel)
    tasks = _tasks(paths, plots_dir, perturbations, opts)
    outputs = collections.defaultdict(dict)
    left = collections.Counter(t[0] for t in tasks)

    def finished(task, value):
        i = task[0]
        outputs[i][task[1]] = value
        left[i] -= 1
        if not left[i]:
            _progress(i, len(paths), _merge(paths[i], outputs[i]), bar)

    try:
        if parallel and len(tasks) > 1:
            pool = _pool(min(jobs, len(tasks)))
            try:
                futures = {pool.submit(_guarded, t[2], t[3], t[4]): t for t in tasks}
                for fut in as_completed(futures):
                    finished(futures[fut], fut.result())
            except BaseException:
                _end_pool(pool)
                raise
            pool.shutdown()
        else:
            for t in tasks:
                finished(t, _guarded(t[2], t[3], t[4]))
    finally:
        bar.close()
    return [_merge(p, outputs[i]) for i, p in enumerate(paths)]


def _end_pool(pool):
    """Stop the pool now: cancel what has not started and kill the workers.

    On an error or an interrupt the harness does not wait for the running cases.
    """
    processes = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        if proc.is_alive():
            proc.kill()
    for proc in processes:
        proc.join(timeout=5)


@dataclass(frozen=True)
class PartError:
    """A part that failed: its one-line message."""

    message: str


def _guarded(fn, args, kwargs):
    """Run one part; a bad input or a bug becomes a `PartError` (run_case reports its own)."""
    try:
        return fn(*args, **kwargs)
    except TripteronRpsError as exc:
        return PartError(str(exc.located(file=args[0]) if exc.file is None else exc))
    except Exception as exc:
        return PartError(internal_error(args[0], exc))


def _merge(path, outputs):
    """The case's CaseResult with its drift rows added (or the first error of its parts)."""
    case = outputs["case"]
    result = CaseResult(path=case.path, mechanism=case.mechanism, trajectory=case.trajectory,
                        rows=list(case.rows), seconds=dict(case.seconds), error=case.error,
                        notes=list(case.notes), models=dict(case.models))
    if result.error or ("forward", ENGINES[0]) not in outputs:  # no checks (or run in the case)
        return result
    for engine in ENGINES:
        value = outputs[("forward", engine)]
        if isinstance(value, PartError):
            result.error, result.rows = value.message, []
            return result
        result.rows += value
    worst = {}
    for engine in ENGINES:
        parts = sorted(((k[2], v) for k, v in outputs.items()
                        if k[0] == "drift" and k[1] == engine), key=lambda kv: kv[0])
        for _, value in parts:
            if isinstance(value, PartError):
                result.error, result.rows = value.message, []
                return result
        if any(value[0] is None for _, value in parts):
            return result  # the replay is left out: run_case gave its rows and note
        worst[engine] = np.concatenate([value[0] for _, value in parts])
        result.seconds[f"drift {engine}"] = sum(value[1] for _, value in parts)
    result.rows += drift_result_rows(result.mechanism, result.trajectory, worst, load_tiers())
    return result


def _progress(i, n, result, bar=None):
    name = result.trajectory or Path(result.path).stem
    write = bar.write if bar is not None else (lambda line: print(line, file=sys.stderr))
    if bar is not None:
        bar.step(name)
    if result.error:
        write(f"[{i + 1}/{n}] {name}: ERROR")
        return
    parts = ", ".join(f"{k} {v:.2f} s" for k, v in result.seconds.items())
    total = sum(result.seconds.values())
    write(f"[{i + 1}/{n}] {result.mechanism}/{name}: {parts} (total {total:.2f} s)")
    for model, info in result.models.items():
        write(f"  model {model} from {info['source']}: left out {info['left_out']}")


def _summary(df):
    lines = [f"{'mechanism':10} {'trajectory':28} {'pair / check':42} {'worst rmse':>10}  "
             "verdict (worst rmse over the gated rows)"]
    for (mech, traj, a, b), g in df.groupby(["mechanism", "trajectory", "model_a", "model_b"],
                                            sort=False):
        gated = g[g.tol.notna()]
        worst = gated.rmse.max() if len(gated) else float("nan")
        label = f"{a} vs {b}" if b != "-" else f"{a}: {', '.join(g.quantity)}"
        verdict = "ok" if g.passed.all() else "FAIL " + ", ".join(g.quantity[~g.passed])
        lines.append(f"{mech:10} {traj:28} {label[:42]:42} {worst:10.2e}  {verdict}")
    return "\n".join(lines)


def _stale(committed_dir, csv_text):
    """Reasons the committed reports differ from a fresh run (empty when current)."""
    reasons = []
    path = committed_dir / "results.csv"
    if not path.is_file():
        return [f"{path} is missing"]
    old, new = read_results(path.read_text()), read_results(csv_text)
    key = ["mechanism", "trajectory", "model_a", "model_b", "quantity"]
    if old[key + ["n_samples"]].astype(str).values.tolist() != \
            new[key + ["n_samples"]].astype(str).values.tolist():
        return ["the rows differ (trajectories, models or quantities changed)"]
    for (o, n) in zip(old.itertuples(), new.itertuples(), strict=True):
        where = f"{o.mechanism}/{o.trajectory} {o.model_a} vs {o.model_b} {o.quantity}"
        if o.passed != n.passed:
            reasons.append(f"{where}: verdict {o.passed} -> {n.passed}")
        # rows of the round-off class (exact models compared; figures ~1e-13 are noise)
        roundoff = tier_of(o.model_a, o.model_b, o.quantity, o.mechanism) in ROUNDOFF_TIERS
        for col in ("rmse", "max_abs"):
            a, b = getattr(o, col), getattr(n, col)
            if roundoff or (abs(a) < NOISE and abs(b) < NOISE):
                continue
            if abs(a - b) > FIGURE_RTOL * max(abs(a), abs(b)):
                reasons.append(f"{where}: {col} {a:.3e} -> {b:.3e}")
    env_path = committed_dir / "versions.json"
    readme = committed_dir / "README.md"
    if env_path.is_file() and readme.is_file():
        import json

        models_path = committed_dir / "models.json"
        models = json.loads(models_path.read_text()) if models_path.is_file() else None
        expected = render_readme(path.read_text(), json.loads(env_path.read_text()),
                                 models=models)
        if readme.read_text() != expected:
            reasons.append(f"{readme} is not what {path} renders to")
    else:
        reasons.append(f"{readme} or {env_path} is missing")
    reasons += latex.stale(committed_dir, path.read_text())
    return reasons


def _default_reports(args):
    """``reports/`` where the harness runs; the committed reports for the catalogue and --check.

    Returns None when the default would overwrite the committed reports with a run of one's own.
    """
    if args.reports:
        return Path(args.reports)
    here = Path.cwd() / "reports"
    if args.check or not args.trajectories:
        return REPORTS if args.check or here.resolve() == REPORTS.resolve() else here
    return None if here.resolve() == REPORTS.resolve() else here


def main(argv=None, prog="python -m validate"):
    """Run the harness; returns the exit status."""
    args = _parser(prog).parse_args(argv)
    with sigterm_raises():
        try:
            return _main(args)
        except TripteronRpsError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        except (KeyboardInterrupt, Terminated) as exc:
            print(f"error: interrupted ({exc or 'SIGINT'}); the reports folder is unchanged",
                  file=sys.stderr)
            return 130 if isinstance(exc, KeyboardInterrupt) else 143


def _main(args):
    if args.jobs < 1:
        raise TripteronRpsError(f"--jobs {args.jobs}: needs at least 1")
    perturbations = parse_perturbations(args.perturb)
    paths = [Path(p) for p in args.trajectories] or sorted(TRAJECTORIES.glob("*.toml")) + sorted(
        TRAJECTORIES.glob("*.csv"))
    opts = options.from_args(args, len(paths))
    reports = _default_reports(args)
    if reports is None:
        raise TripteronRpsError("name a --reports DIR for your own trajectories (reports/ holds "
                                "the committed report of the catalogue)")
    by_stem = collections.defaultdict(list)
    for p in paths:
        by_stem[p.stem].append(str(p))
    for stem, same in by_stem.items():
        if len(same) > 1:
            raise TripteronRpsError(f"trajectories {' and '.join(same)} share the name {stem!r} "
                                    "(the report's rows and plots are named by it); rename one")
    if args.check:
        with tempfile.TemporaryDirectory(prefix="tripteron-rps-check-") as tmp:
            return _run(args, paths, perturbations, opts, Path(tmp), reports, None)
    folder = ReportsFolder(reports)
    with folder.session() as staging:
        return _run(args, paths, perturbations, opts, staging, reports, folder)


def _run(args, paths, perturbations, opts, staging, reports, folder):
    """Run the cases into `staging`; swap it into `folder` (None: --check, compare only)."""
    start = time.perf_counter()
    (staging / "plots").mkdir()
    if args.keep_tables:
        opts = dataclasses.replace(opts, data_dir=str(staging / "data"))
    results = _run_all(paths, staging / "plots", perturbations, args.jobs, opts)
    errors = [r.error for r in results if r.error]
    rows = [row for r in results for row in r.rows]
    for e in errors:
        print(f"error: {e}", file=sys.stderr)
    for r in results:
        for note in r.notes:
            print(f"note: {note}", file=sys.stderr)
    if not rows:
        print("error: no case ran", file=sys.stderr)
        return 2
    models = {name: info for r in results for name, info in r.models.items()}
    csv_text = write_reports(staging, rows, versions(), models)
    df = results_frame(rows)
    print(_summary(df))
    failed = df[~df.passed]
    for r in failed.itertuples():
        print(f"FAIL {r.mechanism}/{r.trajectory} {r.model_a} vs {r.model_b} {r.quantity}: "
              f"rmse {r.rmse:.3e} max_abs {r.max_abs:.3e} > tol {r.tol:.1e}", file=sys.stderr)
    print(f"{len(results)} cases, {len(df)} rows, {len(failed)} failed, "
          f"{time.perf_counter() - start:.1f} s wall", file=sys.stderr)
    if folder is None:
        reasons = _stale(reports, csv_text)
        for reason in reasons:
            print(f"stale: {reason}", file=sys.stderr)
        if errors:
            return 2
        return 1 if reasons or len(failed) else 0
    if errors:
        print("error: bad input; reports left unchanged", file=sys.stderr)
        return 2
    folder.commit()
    return 1 if len(failed) else 0


if __name__ == "__main__":
    sys.exit(main())
