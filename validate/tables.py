"""Every model's table of one case: the built-in models and the researcher's, and keeping them."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd

from tripteron_rps import chunks, load_params
from tripteron_rps.api import solve_chunks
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


def case_chunks(traj, base, perturbations, options, seconds, step=None,
                size=chunks.CHUNK_SAMPLES):
    """Solve the trajectory with every picked model, chunk by chunk, the models in lockstep.

    Args:
        traj: the trajectory (built-in mechanism).
        base: its parameters (`parameters`).
        perturbations: model name -> {dotted field: factor} (`perturb.perturbed`).
        options: `RunOptions`.
        seconds: dict filled with each model's wall time [s].
        step: called with each model's name once it is done (a progress bar), or None.
        size: samples per chunk.

    Each built-in model carries its own state across the chunks (`tripteron_rps.chunks`), so
    a process holds one chunk of every model's table and one chunk's engine arrays. The
    researcher's models are solved (or read) whole first, as their interface gives them the
    whole trajectory, and sliced.

    Returns:
        (provided: name -> the columns it provides; info: the researcher's models' name ->
        {source, left_out}; chunks: yields (rows slice, tables: name -> array
        (n, len(COLUMNS)) of those samples, NaN where a model left a column out)).
    """
    mech = traj.mechanism
    columns = COLUMNS[mech]
    provided, info, solvers, whole = {}, {}, {}, {}
    for name, model, variant in models_of(mech):
        if options.wants(name):
            params = perturbed(base, perturbations.get(name, {}))
            solvers[name] = solve_chunks(params, traj, model=model, variant=variant, size=size)
            provided[name] = tuple(columns[1:])
    if len(solvers) + len(options.user) < 2:
        names = [*solvers, *(spec.name for spec in options.user)]
        raise InputError(f"only {len(names)} model runs for {mech} ({', '.join(names)}): "
                         "--models must pick at least two models of this mechanism",
                         file=traj.source or None)
    for spec in options.user:
        start = time.perf_counter()
        whole[spec.name], provided[spec.name] = user_table(spec, base, traj, columns,
                                                           INPUTS[mech])
        seconds[spec.name] = time.perf_counter() - start
        gone = left_out(column_groups(mech), provided[spec.name])
        info[spec.name] = {"source": spec.describe(), "left_out": describe_left_out(gone)}

    def run():
        for first, stop in chunks.spans(len(traj), size):
            tables = {}
            for name, solver in solvers.items():
                start = time.perf_counter()
                rows, tables[name] = next(solver)
                assert (rows.start, rows.stop) == (first, stop)
                seconds[name] = seconds.get(name, 0.0) + time.perf_counter() - start
            tables.update((name, table[first:stop]) for name, table in whole.items())
            yield slice(first, stop), tables
        if step:
            for name in [*solvers, *whole]:
                step(name)

    return provided, info, run()


class Kept:
    """``--keep-tables``: each model's table streamed to `folder`/<model>.csv chunk by chunk.

    ``t`` and the columns the model provides; the same text as the table written whole.
    """

    def __init__(self, provided, columns, folder):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.provided, self.columns, self.started = provided, columns, set()

    def add(self, tables):
        """Append one chunk: model name -> its table of the chunk's samples."""
        for name, table in tables.items():
            cols = ["t", *self.provided[name]]
            index = [self.columns.index(c) for c in cols]
            frame = pd.DataFrame(np.asarray(table)[:, index], columns=cols)
            first = name not in self.started
            self.started.add(name)
            frame.to_csv(self.folder / f"{name}.csv", index=False, float_format="%.17g",
                         lineterminator="\n", mode="w" if first else "a", header=first)


def keep(tables, provided, columns, folder):
    """Write each model's table (``t`` and the columns it provides) to `folder`/<model>.csv."""
    Kept(provided, columns, folder).add(tables)
