"""One case of a mechanism folder: the engines and the researcher's models, relative gates.

A mechanism of the user's own: the generic engines, the yaml's ``analytic:`` model and any
``--model`` / ``--table``.

Models: ``pinocchio`` and ``mujoco`` (the generic engines, `tripteron_rps.engines.registry`),
``analytic`` when the yaml names ``analytic: module:function`` (imported from the mechanism
folder), and every ``--model`` / ``--table``. The gate of every row is relative: RMSE and max
abs error <= 1e-10 x max(1, max |x| over the group in both tables); columns the engines mark
indeterminate (redundant closures) are reported without a gate.
"""

from __future__ import annotations

import time
from pathlib import Path

from tripteron_rps.engines import registry
from tripteron_rps.errors import InputError, TripteronRpsError
from tripteron_rps.mechanism import load_mechanism, output_columns
from tripteron_rps.mechanism.motion import load_motion
from tripteron_rps.trajectory import peek_mechanism

from . import plots
from .compare import compare_partial, pairs_of
from .gates import load_tiers
from .models import ModelSpec, describe_left_out, left_out, user_table
from .tables import keep

ENGINES = ("pinocchio", "mujoco")
RELATIVE = 1e-10  # the relative gate's factor (round-off on the group's scale)
QUANTITIES = ("act", "joint_force", "joint_moment", "loop_force", "loop_moment", "lock")


def is_generic(path):
    """Whether `path` is a TOML trajectory of a mechanism other than the two built-in ones.

    The papers' own section-9 folders (`models/tripteron/`, `models/rps/`) share the built-in
    names, which mean the special engines: a trajectory of such a folder names it by path
    (``mechanism = "../../models/rps"``).
    """
    try:
        mech = peek_mechanism(path)
    except TripteronRpsError:
        return False  # the trajectory loader reports it, located
    return isinstance(mech, str) and mech not in ("tripteron", "rps")


def groups(mech, columns):
    """Quantity groups of a section-9 mechanism, in report order (empty groups left out)."""
    joints = {f"{j.name}_{c}" for j in mech.joints for c in ("fx", "fy", "fz", "mx", "my", "mz")}
    loops = {c for c in columns if c.startswith("loop") and c not in joints}
    out = {
        "act": [c for c in columns if c.startswith("act_")],
        "joint_force": [c for c in columns if c in joints and c[-2] == "f"],
        "joint_moment": [c for c in columns if c in joints and c[-2] == "m"],
        "loop_force": [c for c in columns if c in loops and c[-2] == "f"],
        "loop_moment": [c for c in columns if c in loops and c[-2] == "m"],
        "lock": [c for c in columns if c.startswith("lock_")],
    }
    return {q: cols for q, cols in out.items() if cols}


def _indeterminate(registry, mech, engines):
    """Columns any engine that ran marks indeterminate (redundant closure rows)."""
    return frozenset().union(*(registry.indeterminate_columns(mech, e) for e in engines))


def run_generic(path, result, plots_dir, options):
    """Fill `result` (a `runner.CaseResult`) for a trajectory of a mechanism folder."""
    path = Path(path)
    mech = load_mechanism(peek_mechanism(path), relative_to=path.parent)
    traj = load_motion(path, mech)
    columns = output_columns(mech)
    result.mechanism, result.trajectory = mech.name, traj.name
    tables, provided = {}, {}
    for engine in ENGINES:
        if not options.wants(engine):
            continue
        start = time.perf_counter()
        tables[engine] = registry.solve_mechanism(mech, traj, model=engine)[columns].to_numpy(
            dtype=float)
        result.seconds[engine] = time.perf_counter() - start
        provided[engine] = tuple(columns[1:])
    specs = list(options.user)
    if mech.analytic and options.wants("analytic"):
        specs.insert(0, ModelSpec("analytic", "function", mech.analytic, str(mech.folder)))
    quantity_groups = groups(mech, columns)
    for spec in specs:
        start = time.perf_counter()
        tables[spec.name], provided[spec.name] = user_table(spec, mech, traj, columns,
                                                            list(mech.actuated))
        result.seconds[spec.name] = time.perf_counter() - start
        gone = left_out(quantity_groups, provided[spec.name])
        result.models[spec.name] = {"source": spec.describe(), "left_out": describe_left_out(gone)}
    if len(tables) < 2:
        raise InputError(f"only {len(tables)} model runs for {mech.name}: --models must pick at "
                         "least two", file=str(path))
    indeterminate = _indeterminate(registry, mech, [e for e in ENGINES if e in tables])
    names = [m for m in ("analytic", *ENGINES) if m in tables] + [s.name for s in options.user
                                                                   if s.name in tables]
    result.rows = compare_partial(mech.name, traj.name, tables, provided,
                                  pairs_of(mech.name, names), load_tiers(),
                                  columns=columns, groups=quantity_groups, relative=RELATIVE,
                                  indeterminate=indeterminate)
    if plots_dir is not None:
        plots.plot_generic(mech.name, traj, tables, columns, quantity_groups, indeterminate,
                           Path(plots_dir) / f"{traj.name}.png", pdf=options.pdf)
    if options.data_dir is not None:
        keep(tables, provided, columns, Path(options.data_dir) / traj.name)
    return result
