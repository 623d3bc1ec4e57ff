"""Run one trajectory through every model and every check: the unit of work of the harness."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tripteron_rps import TripteronRpsError, load_trajectory, solve_array
from tripteron_rps.columns import COLUMNS

from . import checks, plots, progress
from .compare import compare_partial, models_of, pairs_of
from .gates import load_tiers
from .options import RunOptions
from .tables import case_tables, keep, parameters


@dataclass
class CaseResult:
    """What one case gives back to the harness (picklable, for `--jobs`)."""

    path: str
    mechanism: str = ""
    trajectory: str = ""
    rows: list = field(default_factory=list)
    seconds: dict = field(default_factory=dict)
    error: str | None = None
    models: dict = field(default_factory=dict)  # the researcher's: name -> {source, left_out}


def perturbed(params, perturbations):
    """`params` with fields scaled: ``{"ee_mass": 1.01, "upper.mass": 0.99}``."""
    for dotted, factor in perturbations.items():
        head, _, rest = dotted.partition(".")
        if not hasattr(params, head):
            raise TripteronRpsError(f"--perturb: {type(params).__name__} has no field {head!r}")
        value = getattr(params, head)
        if rest:
            value = perturbed(value, {rest: factor})
        else:
            value = type(value)(np.asarray(value) * factor) if np.ndim(value) == 0 else (
                np.asarray(value) * factor)
        params = dataclasses.replace(params, **{head: value})
    return params


def _fine(traj):
    """The trajectory re-sampled at half its step (TOML only), for RK4 mid-steps."""
    if not traj.source.endswith(".toml"):
        return None
    return load_trajectory(traj.source, refine=2)


def run_case(path, plots_dir=None, perturbations=None, *, options=None):
    """Run every model and check on one trajectory file.

    Args:
        path: trajectory file.
        plots_dir: where to write ``<trajectory>.png`` and ``.pdf`` (None: no plot).
        perturbations: model name -> {dotted field: factor}, to show that a gate can fail.
        options: `RunOptions` (models picked, the researcher's models, ``--params``, checks,
            kept tables); default: every built-in model and every check.

    Returns:
        CaseResult; `error` is the located message of a bad input (the case then has no rows).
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
        tables, provided, result.models = case_tables(traj, base, perturbations, options,
                                                      result.seconds, bar.step)
        rows = compare_partial(traj.mechanism, traj.name, tables, provided,
                               pairs_of(traj.mechanism, list(tables)), tiers)
        if not options.checks or "analytic" not in tables:
            return _finish(result, traj, tables, provided, rows, plots_dir, options, bar)
        start = time.perf_counter()
        rows += checks.energy_rows(base, traj, tables, tiers)
        analytic = perturbed(base, perturbations.get("analytic", {}))
        rows += checks.forward_rows(base, traj, tables["analytic"], tiers)
        fine = _fine(traj)
        if fine is not None:
            fine_table = solve_array(analytic, fine)
            if traj.mechanism == "tripteron":
                reference = traj.q
            else:
                index = [COLUMNS["rps"].index(c) for c in ("px", "py", "pz")]
                reference = tables["analytic"][:, index]
            rows += checks.drift_rows(base, traj, fine, fine_table, reference, tiers)
        result.seconds["checks"] = time.perf_counter() - start
        bar.step("checks")
        return _finish(result, traj, tables, provided, rows, plots_dir, options, bar)
    except TripteronRpsError as exc:
        result.error = str(exc.located(file=path) if exc.file is None else exc)
    except Exception as exc:  # a bug, not bad input: report it as this case's error, run the rest
        import traceback

        where = traceback.extract_tb(exc.__traceback__)[-1]
        result.error = (f"{path}: internal error {type(exc).__name__}: {exc} "
                        f"({Path(where.filename).name}:{where.lineno})")
    finally:
        bar.close()
    return result


def _finish(result, traj, tables, provided, rows, plots_dir, options, bar):
    """Plots and kept tables of a case whose rows are complete."""
    if plots_dir is not None:
        plots.plot_case(traj, tables, Path(plots_dir) / f"{traj.name}.png", pdf=options.pdf)
    bar.step("plots")
    if options.data_dir is not None:
        keep(tables, provided, COLUMNS[traj.mechanism], Path(options.data_dir) / traj.name)
    result.rows = rows
    return result
