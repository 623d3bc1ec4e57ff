"""Every model's table of one case: the built-in models and the researcher's, and keeping them."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd

from tripteron_rps import load_params, solve_array
from tripteron_rps.columns import COLUMNS, INPUTS, column_groups
from tripteron_rps.errors import InputError

from .compare import models_of
from .models import describe_left_out, left_out, user_table
from .perturb import perturbed


def parameters(traj, options):
    """The built-in models' parameters: ``--params`` when given (of the trajectory's mechanism)."""
    if options.params is None:
        return load_params(traj.mechanism)
    params = load_params(options.params)
    if params.mechanism != traj.mechanism:
        raise InputError(f"parameters for {params.mechanism!r} (--params), the trajectory "
                         f"{Path(traj.source).name} is for {traj.mechanism!r}",
                         file=options.params_as_given or options.params)
    return params


def case_tables(traj, base, perturbations, options, seconds, step=None):
    """Solve the trajectory with every picked model.

    Args:
        traj: the trajectory (built-in mechanism).
        base: its parameters (`parameters`).
        perturbations: model name -> {dotted field: factor} (`perturb.perturbed`).
        options: `RunOptions`.
        seconds: dict filled with each model's wall time [s].
        step: called with each model's name once it is done (a progress bar), or None.

    Returns:
        (tables: name -> array (N, len(COLUMNS)), NaN where a model left a column out;
        provided: name -> the columns it provides; info: name -> {source, left_out}).
    """
    mech = traj.mechanism
    columns = COLUMNS[mech]
    tables, provided, info = {}, {}, {}
    for name, model, variant in models_of(mech):
        if not options.wants(name):
            continue
        params = perturbed(base, perturbations.get(name, {}))
        start = time.perf_counter()
        tables[name] = solve_array(params, traj, model=model, variant=variant)
        seconds[name] = time.perf_counter() - start
        provided[name] = tuple(columns[1:])
        if step:
            step(name)
    for spec in options.user:
        start = time.perf_counter()
        tables[spec.name], provided[spec.name] = user_table(spec, base, traj, columns,
                                                            INPUTS[mech])
        seconds[spec.name] = time.perf_counter() - start
        gone = left_out(column_groups(mech), provided[spec.name])
        info[spec.name] = {"source": spec.describe(), "left_out": describe_left_out(gone)}
        if step:
            step(spec.name)
    if len(tables) < 2:
        raise InputError(f"only {len(tables)} model runs for {mech} ({', '.join(tables)}): "
                         "--models must pick at least two models of this mechanism",
                         file=traj.source or None)
    return tables, provided, info


def keep(tables, provided, columns, folder):
    """Write each model's table (``t`` and the columns it provides) to `folder`/<model>.csv."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for name, table in tables.items():
        cols = ["t", *provided[name]]
        index = [columns.index(c) for c in cols]
        frame = pd.DataFrame(np.asarray(table)[:, index], columns=cols)
        frame.to_csv(folder / f"{name}.csv", index=False, float_format="%.17g",
                     lineterminator="\n")
