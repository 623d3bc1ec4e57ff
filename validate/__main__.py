"""`python -m validate [TRAJECTORY ...] [--reports DIR] [--check] [--jobs N]`.

Also `tripteron-rps validate` (the same harness). Your own models: `--model module:function`,
`--table NAME=FILE.csv`, `--models a,b`, `--params`, `--keep-tables`, `--no-checks`
(docs/validating-your-model.md; the columns: docs/columns.md). Paths are relative to the folder
it is run in.

Exit status: 0 every gate holds, 1 a gate fails (the failing rows are printed), 2 bad input
(a trajectory that cannot be read, reached or solved; its error is printed, the other cases
still run, and nothing is moved into the reports folder).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from tripteron_rps.errors import TripteronRpsError

from . import latex, options, progress
from .gates import tier_of
from .report import read_results, render_readme, results_frame, versions, write_reports
from .runner import run_case

ROOT = Path(__file__).resolve().parent.parent
TRAJECTORIES = Path(__file__).resolve().parent / "trajectories"
REPORTS = ROOT / "reports"
NOISE = 1e-12  # figures below this are round-off noise, not staleness (ARCHITECTURE.md s. 8)
ROUNDOFF_TIERS = {"roundoff", "energy", "forward_exact"}
# Other figures (soft constraints, simulation drift) are stale when they move by more than this
# fraction: the simulations amplify round-off (the mechanisms are open-loop unstable under
# prescribed forces), so a change in the last printed digit is not a change of the physics.
FIGURE_RTOL = 1e-2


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


def _perturbations(specs):
    out = {}
    for spec in specs:
        try:
            model, rest = spec.split(":", 1)
            field, factor = rest.split("=", 1)
            out.setdefault(model, {})[field] = float(factor)
        except ValueError:
            raise SystemExit(f"error: --perturb {spec!r}: expected MODEL:FIELD=FACTOR") from None
    return out


def _run_all(paths, plots_dir, perturbations, jobs, opts=None):
    opts = opts or options.RunOptions()
    results = []
    parallel = jobs > 1 and len(paths) > 1
    # one bar over the cases; inside a case a bar over its models when cases run one at a time
    bar = progress.bar(len(paths), "cases", progress.enabled() and len(paths) > 1)
    opts = dataclasses.replace(opts, progress=progress.enabled() and not parallel)
    args = [(str(p), str(plots_dir), perturbations) for p in paths]
    try:
        if parallel:
            with ProcessPoolExecutor(max_workers=min(jobs, len(paths))) as pool:
                futures = [pool.submit(run_case, *a, options=opts) for a in args]
                for i, fut in enumerate(futures):
                    results.append(fut.result())
                    _progress(i, len(paths), results[-1], bar)
        else:
            for i, a in enumerate(args):
                results.append(run_case(*a, options=opts))
                _progress(i, len(paths), results[-1], bar)
    finally:
        bar.close()
    return results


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

        expected = render_readme(path.read_text(), json.loads(env_path.read_text()))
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
    perturbations = _perturbations(args.perturb)
    paths = [Path(p) for p in args.trajectories] or sorted(TRAJECTORIES.glob("*.toml")) + sorted(
        TRAJECTORIES.glob("*.csv"))
    try:
        opts = options.from_args(args, len(paths))
    except TripteronRpsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    reports = _default_reports(args)
    if reports is None:
        print("error: name a --reports DIR for your own trajectories (reports/ holds the "
              "committed report of the catalogue)", file=sys.stderr)
        return 2
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix=".validate-", dir=reports.parent if
                                     reports.parent.exists() else None) as tmp:
        staging = Path(tmp) / "reports"
        (staging / "plots").mkdir(parents=True)
        if args.keep_tables:
            opts = dataclasses.replace(opts, data_dir=str(staging / "data"))
        results = _run_all(paths, staging / "plots", perturbations, max(1, args.jobs), opts)
        errors = [r.error for r in results if r.error]
        rows = [row for r in results for row in r.rows]
        for e in errors:
            print(f"error: {e}", file=sys.stderr)
        if not rows:
            print("error: no case ran", file=sys.stderr)
            return 2
        env = versions()
        models = {name: info for r in results for name, info in r.models.items()}
        csv_text = write_reports(staging, rows, env, models)
        df = results_frame(rows)
        print(_summary(df))
        failed = df[~df.passed]
        for r in failed.itertuples():
            print(f"FAIL {r.mechanism}/{r.trajectory} {r.model_a} vs {r.model_b} {r.quantity}: "
                  f"rmse {r.rmse:.3e} max_abs {r.max_abs:.3e} > tol {r.tol:.1e}", file=sys.stderr)
        print(f"{len(results)} cases, {len(df)} rows, {len(failed)} failed, "
              f"{time.perf_counter() - start:.1f} s wall", file=sys.stderr)
        if args.check:
            reasons = _stale(reports, csv_text)
            for reason in reasons:
                print(f"stale: {reason}", file=sys.stderr)
            if errors:
                return 2
            return 1 if reasons or len(failed) else 0
        if errors:
            print("error: bad input; reports left unchanged", file=sys.stderr)
            return 2
        _replace(staging, reports)
    return 1 if len(failed) else 0


def _replace(staging, reports):
    """Move the finished reports into place, keeping files of the old folder we do not own."""
    reports.mkdir(parents=True, exist_ok=True)
    keep = {"bench.md"}
    old = Path(tempfile.mkdtemp(prefix=".old-", dir=reports.parent))
    for item in reports.iterdir():
        if item.name not in keep:
            shutil.move(str(item), old / item.name)
    try:
        for item in staging.iterdir():
            shutil.move(str(item), reports / item.name)
    except BaseException:
        for item in old.iterdir():
            shutil.move(str(item), reports / item.name)
        raise
    shutil.rmtree(old)


if __name__ == "__main__":
    sys.exit(main())
