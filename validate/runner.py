"""Run one trajectory through every model and every check: the units of work of the harness.

A case is split into parts that `python -m validate --jobs N` runs in parallel processes:
`run_case` (every model, the pairwise comparison, the energy and forward checks, the plot) and
`drift_part` (the windowed RK4 replay of one engine, `checks.WINDOW`), so a long trajectory
keeps more than one core busy. `run_case(..., drift=True)` runs everything in
this process.
"""

from __future__ import annotations

import csv
import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tripteron_rps import InputError, TripteronRpsError, chunks, load_params, load_trajectory
from tripteron_rps.api import solve_chunks
from tripteron_rps.columns import COLUMNS

from . import checks, plots, progress
from .compare import Comparison, error_row, models_of, pairs_of
from .gates import load_tiers
from .options import RunOptions
from .perturb import perturbed
from .tables import Kept, case_chunks, parameters

ENGINES = ("pinocchio", "mujoco")
MODEL_NAMES = ("analytic", "pinocchio", "mujoco", "pinocchio-original", "mujoco-original")
#: A CSV's grid is uniform when every step is within this fraction of the mean step: RK4 then
#: takes the odd samples as its half steps (their offset from the mid-point is below 1e-6 h).
UNIFORM_RTOL = 1e-6


@dataclass
class CaseResult:
    """What one case gives back to the harness (picklable, for `--jobs`)."""

    path: str
    mechanism: str = ""
    trajectory: str = ""
    rows: list = field(default_factory=list)
    seconds: dict = field(default_factory=dict)
    error: str | None = None
    notes: list = field(default_factory=list)
    models: dict = field(default_factory=dict)  # the researcher's: name -> {source, left_out}


def parse_perturbations(specs):
    """``MODEL:FIELD=FACTOR`` options -> model -> {field: factor}, checked before any case runs.

    Raises:
        InputError: malformed, unknown model, a field no mechanism has, a factor that is not a
            finite number.
    """
    out = {}
    bases = [load_params(m) for m in ("tripteron", "rps")]
    for spec in specs:
        model, colon, rest = spec.partition(":")
        name, equals, factor = rest.partition("=")
        if not (colon and equals and model and name):
            raise InputError(f"--perturb {spec!r}: expected MODEL:FIELD=FACTOR, e.g. "
                             "analytic:ee_mass=1.01")
        if model not in MODEL_NAMES:
            raise InputError(f"--perturb {spec!r}: unknown model {model!r} (one of "
                             f"{', '.join(MODEL_NAMES)})")
        try:
            value = float(factor)
        except ValueError:
            value = float("nan")
        if not np.isfinite(value):
            raise InputError(f"--perturb {spec!r}: factor {factor!r} is not a finite number")
        reasons = []
        for base in bases:
            try:
                perturbed(base, {name: value})
            except InputError as exc:
                reasons.append(str(exc).removeprefix("--perturb: "))
        if len(reasons) == len(bases):
            raise InputError(f"--perturb {spec!r}: {'; '.join(reasons)}")
        out.setdefault(model, {})[name] = value
    return out


def _applicable(params, perturbations):
    """The perturbations whose field this mechanism's parameters have."""
    ok = {}
    for name, factor in perturbations.items():
        try:
            perturbed(params, {name: factor})
        except InputError:
            continue
        ok[name] = factor
    return ok


def _csv_derivatives_given(traj):
    """Whether a CSV gives both derivative levels itself (its header; else they were fitted)."""
    with open(traj.source, encoding="utf-8-sig", newline="") as f:
        header = {cell.strip() for cell in next(csv.reader(f), [])}
    return all(f"{n}{s}" in header for n in traj.names for s in ("d", "dd"))


def left_out(traj):
    """Why the windowed replay cannot run on this trajectory, or None when it can.

    It runs on every TOML (re-sampled at half its step) and on a CSV whose grid is uniform and
    which gives both derivative levels (every second sample is then an RK4 step).
    """
    if traj.source.endswith(".toml"):
        return None
    if len(traj) < 3:
        return f"{len(traj)} samples: an RK4 step needs three"
    steps = np.diff(traj.t)
    if np.max(np.abs(steps - steps.mean())) > UNIFORM_RTOL * steps.mean():
        return f"the time grid is not uniform (steps {steps.min():.6g} to {steps.max():.6g} s)"
    if not _csv_derivatives_given(traj):
        return "the derivatives are not given (fitted ones are not exact enough)"
    h_max = checks.RK4_STEP_MAX[traj.mechanism]
    if 2 * steps.mean() > h_max * (1 + 1e-9):
        return (f"its RK4 step (two samples, {2 * steps.mean():.3g} s) is coarser than the "
                f"{h_max:g} s at which the drift gate holds")
    return None


def replay_refine(traj):
    """RK4 steps per sample step of a TOML trajectory's replay (a power of two, >= 1).

    The replay's RK4 step is at most `checks.RK4_STEP_MAX` of the mechanism (the step at which
    its drift gate holds), whatever the file's step: a coarser file is replayed on a refined
    grid (the analytical forces are evaluated there too; TOML expressions allow it).
    """
    h = traj.t[1] - traj.t[0] if len(traj) > 1 else 0.0
    m = 1
    while h / m > checks.RK4_STEP_MAX[traj.mechanism] * (1 + 1e-9):
        m *= 2
    return m


def replay_grid(traj):
    """The half-step grid of the windowed RK4 replay (None when `left_out` says why not).

    TOML: the file re-sampled at half the RK4 step (`replay_refine`: every sample of `traj`
    bit for bit, and the points between). CSV: the file's own samples; a last sample that
    would leave half an RK4 step is dropped.
    """
    if left_out(traj) is not None:
        return None
    if traj.source.endswith(".toml"):
        return load_trajectory(traj.source, refine=2 * replay_refine(traj))
    n = len(traj) - (len(traj) + 1) % 2  # odd
    return dataclasses.replace(traj, t=traj.t[:n], q=traj.q[:n], qd=traj.qd[:n],
                               qdd=traj.qdd[:n])


def replay_windows(path):
    """Number of replay windows of a trajectory file (0: left out, or it cannot be read)."""
    try:
        traj = load_trajectory(path)
    except TripteronRpsError:
        return 0  # run_case reports the error
    if left_out(traj) is not None:
        return 0
    h = traj.t[1] - traj.t[0] if len(traj) > 1 else 1.0
    if traj.source.endswith(".toml"):
        m = replay_refine(traj)
        n_out, h_rk4 = m * (len(traj) - 1) + 1, h / m
    else:
        n_out, h_rk4 = (len(replay_grid(traj)) + 1) // 2, 2 * h
    every = max(1, int(round(checks.WINDOW / h_rk4)))
    return checks.rk4.restart_samples(n_out, every).size


def drift_part(path, perturbations, engine, windows=None, params=None):
    """Worst drift of each window of one engine's windowed replay [m], shape (W,), or None.

    None when the replay is left out (`left_out` says why). The forces are the
    (perturbed) analytical model's on the half-step grid; the engine is
    simulated with the unperturbed parameters (so a wrong analytical model drifts).
    `windows` = (first, stop) replays windows first..stop-1 only (None: all). `params`: a
    parameter file replacing the catalogue's (``--params``), or None. The analytical model
    runs in chunks (`tripteron_rps.chunks`): only its forces and the reference are kept.
    """
    traj = load_trajectory(path)
    base = load_params(params or traj.mechanism)
    fine = replay_grid(traj)
    if fine is None:
        return None
    analytic = perturbed(base, _applicable(base, (perturbations or {}).get("analytic", {})))
    every = checks.window_steps(fine.t)
    _, k0, k1 = checks.rk4.replay_span((len(fine) + 1) // 2, every, windows)
    act_cols = checks.cols(traj.mechanism, checks.ACT[traj.mechanism])
    act = np.full((len(fine), len(act_cols)), np.nan)
    centroid = np.full((len(fine), 3), np.nan)
    for rows, table in solve_chunks(analytic, fine):
        act[rows] = table[:, act_cols]
        if traj.mechanism == "rps":
            centroid[rows] = table[:, checks.cols("rps", ["px", "py", "pz"])]
    span = slice(2 * k0, 2 * k1 + 1, 2)
    reference = fine.q[span] if traj.mechanism == "tripteron" else centroid[span]
    return checks.window_drift(engine, base, fine, act, reference, every, windows)


def drift_result_rows(mechanism, trajectory, worst, tiers):
    """The ``drift_window`` rows from each engine's per-window worst drift (engine -> (W,))."""
    return [error_row(mechanism, trajectory, engine, "-", "drift_window", worst[engine], tiers)
            for engine in ENGINES]


def forward_part(path, perturbations, engine, params=None):
    """The ``forward_acc`` row of one engine (a part of its own for `--jobs`), chunk by chunk."""
    traj = load_trajectory(path)
    base = load_params(params or traj.mechanism)
    analytic = perturbed(base, _applicable(base, (perturbations or {}).get("analytic", {})))
    forward = checks.Forward(base, traj.mechanism, engines=(engine,))
    for rows, table in solve_chunks(analytic, traj):
        forward.add(chunks.piece(traj, rows.start, rows.stop), table)
    return forward.rows(traj.name, load_tiers())


def run_case(path, plots_dir=None, perturbations=None, drift=True, forward=True, *,
             options=None):
    """Run every model and check on one trajectory file.

    Args:
        path: trajectory file.
        plots_dir: where to write ``<trajectory>.png`` and ``.pdf`` (None: no plot).
        perturbations: model name -> {dotted field: factor}, to show that a gate can fail
            (fields this mechanism does not have are skipped).
        drift: run the windowed replay here too (False: the caller runs `drift_part`).
        forward: run the forward-dynamics checks here too (False: the caller runs
            `forward_part`).
        options: `RunOptions` (models picked, the researcher's models, ``--params``, checks,
            kept tables); default: every built-in model and every check.

    Returns:
        CaseResult; `error` is the located message of a bad input (the case then has no rows);
        `notes` says which checks were left out and why.
    """
    result = CaseResult(path=str(path))
    perturbations = perturbations or {}
    options = options or RunOptions()
    bar = progress.bar(0, Path(path).stem, False)
    try:
        from .generic import is_generic, run_generic

        if is_generic(path):
            return run_generic(path, result, plots_dir, options)
        traj = load_trajectory(path)
        result.mechanism, result.trajectory = traj.mechanism, traj.name
        base = parameters(traj, options)
        tiers = load_tiers()
        n_models = sum(options.wants(m) for m, _, _ in models_of(traj.mechanism))
        bar = progress.bar(n_models + len(options.user) + 2, traj.name, options.progress)
        provided, result.models, parts = case_chunks(traj, base, perturbations, options,
                                                     result.seconds, bar.step)
        checked = options.checks and "analytic" in provided
        rows, check_seconds = _stream(result, traj, base, provided, parts, plots_dir, options,
                                      tiers, checked and forward, checked)
        if not checked:
            return _finish(result, rows, bar)
        start = time.perf_counter()
        reason = left_out(traj)
        if reason is not None:
            result.notes.append(f"{path}: drift_window left out: {reason}")
            rows += [checks.left_out_row(traj.mechanism, traj.name, "drift_window", engine)
                     for engine in ENGINES]
        elif drift:
            worst = {e: drift_part(path, perturbations, e, params=options.params)
                     for e in ENGINES}
            rows += drift_result_rows(traj.mechanism, traj.name, worst, tiers)
        result.seconds["checks"] = check_seconds + time.perf_counter() - start
        bar.step("checks")
        return _finish(result, rows, bar)
    except TripteronRpsError as exc:
        result.error = str(exc.located(file=path) if exc.file is None else exc)
    except Exception as exc:  # a bug, not bad input: report it as this case's error, run the rest
        result.error = internal_error(path, exc)
    finally:
        bar.close()
    return result


def _stream(result, traj, base, provided, parts, plots_dir, options, tiers, forward, energy):
    """Every model's table, chunk by chunk, through the comparison and checks; then the plot.

    Each chunk goes to the comparison, the energy and forward checks, the plot's samples
    (`plots.Decimated`) and the kept tables (`tables.Kept`), then is dropped.

    Returns:
        (the comparison rows, then the energy and forward rows when asked; the seconds spent
        in those checks).
    """
    mech, names = traj.mechanism, list(provided)
    comparison = Comparison(mech, traj.name, provided, pairs_of(mech, names))
    energy_check = checks.Energy(base, mech) if energy else None
    forward_check = checks.Forward(base, mech) if forward else None
    figure = plots.Decimated(len(traj)) if plots_dir is not None else None
    kept = (Kept(provided, COLUMNS[mech], Path(options.data_dir) / traj.name)
            if options.data_dir is not None else None)
    seconds = 0.0
    for rows, tables in parts:
        comparison.add(tables)
        start = time.perf_counter()
        piece = chunks.piece(traj, rows.start, rows.stop)
        if energy_check is not None:
            energy_check.add(piece, tables)
        if forward_check is not None:
            forward_check.add(piece, tables["analytic"])
        seconds += time.perf_counter() - start
        if figure is not None:
            figure.add(rows, tables)
        if kept is not None:
            kept.add(tables)
    out = comparison.rows(tiers)
    if energy_check is not None:
        out += energy_check.rows(traj.name, tiers)
    if forward_check is not None:
        out += forward_check.rows(traj.name, tiers)
    if figure is not None:
        plots.plot_case(traj, figure.tables(), Path(plots_dir) / f"{traj.name}.png",
                        pdf=options.pdf, every=figure.every)
    return out, seconds


def _finish(result, rows, bar):
    """A case whose rows are complete (its plot and kept tables are written)."""
    bar.step("plots")
    result.rows = rows
    return result


def internal_error(path, exc):
    """The one-line message of an unexpected exception, with where it was raised."""
    import traceback

    where = traceback.extract_tb(exc.__traceback__)[-1]
    return (f"{path}: internal error {type(exc).__name__}: {exc} "
            f"({Path(where.filename).name}:{where.lineno})")


def drift_task(path, perturbations, engine, windows=None, params=None):
    """`drift_part` for the process pool: (worst per window or None, seconds)."""
    start = time.perf_counter()
    worst = drift_part(path, perturbations, engine, windows, params)
    return worst, time.perf_counter() - start


def worker_init(parent_pid):
    """Initializer of the `--jobs` pool's workers: they die with the harness.

    On Linux ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` makes the kernel kill the worker when its
    parent dies, even by SIGKILL; a parent gone before that call is caught by comparing the
    parent's pid. SIGINT is ignored: the harness itself handles Ctrl-C and ends its workers.
    """
    import ctypes
    import os
    import signal
    import sys

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        pr_set_pdeathsig = 1
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent_pid:
        os._exit(1)
