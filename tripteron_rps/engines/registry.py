"""The engines that solve any section-9 mechanism, by name.

Each entry names a module exposing ``solve_states(mech, traj, start=None) -> (table (N,
len(output_columns)), q, qd, qdd (N, n))`` (`start`: a closed configuration near sample 0 to
continue from, the previous chunk's last) and ``indeterminate_columns(mech) -> set[str]``.
Modules are imported on first use, so a missing engine package only matters when that engine
is asked for. An engine registers with
`register` (the built-in entries are below).
"""

from __future__ import annotations

import importlib

import numpy as np
import pandas as pd

from .. import chunks
from ..blas import single_thread
from ..errors import InputError, TripteronRpsError
from ..mechanism.description import output_columns

_ENGINES = {
    "pinocchio": "tripteron_rps.engines.pinocchio_engine.generic",
    "mujoco": "tripteron_rps.engines.mujoco_engine.generic",
}


def register(name, module):
    """Register (or replace) the engine `name` as the module path `module`."""
    _ENGINES[name] = module


def engine_names():
    """The registered engine names."""
    return tuple(_ENGINES)


def engine(name):
    """The engine module called `name` (InputError when unknown or not importable)."""
    if name not in _ENGINES:
        raise InputError(f"unknown model {name!r} for a section-9 mechanism (one of "
                         f"{', '.join(_ENGINES)})")
    try:
        return importlib.import_module(_ENGINES[name])
    except ModuleNotFoundError as exc:
        raise InputError(f"model {name!r} is not available: {exc}") from None


def _piece(module, mech, piece, start):
    """One chunk: ((table, tree q), the closed configuration of its last sample)."""
    table, q = module.solve_states(mech, piece, start=start)[:2]
    return (table, q), q[-1].copy()


def solve_states(mech, traj, model="pinocchio", size=chunks.CHUNK_SAMPLES):
    """`solve_mechanism`'s array and the tree configurations: (table (N, n_cols), q (N, n)).

    q is in the engine's coordinate order (its ``coord_names``). Solved chunk by chunk
    (`tripteron_rps.chunks`), the continuation carried across chunk borders: the engine's
    per-sample arrays are those of one chunk, whatever the trajectory's length.

    Raises:
        TripteronRpsError: bad input, or a pose the engine cannot solve (located at the
            trajectory file and the first bad sample).
    """
    if traj.q.shape[1] != len(mech.actuated):
        raise InputError(f"the trajectory has {traj.q.shape[1]} coordinates, {mech.name} "
                         f"{len(mech.actuated)} actuated joints", file=traj.source or None)
    module = engine(model)
    try:
        with single_thread():  # small dense solves: threads cost more than they save
            parts = [out for _, out in chunks.run(traj, lambda piece, start: _piece(
                module, mech, piece, start), size)]
    except TripteronRpsError as exc:
        raise exc.located(file=traj.source or None) from None
    return tuple(parts[0][k] if len(parts) == 1 else np.concatenate([p[k] for p in parts])
                 for k in (0, 1))


def solve_mechanism(mech, traj, model="pinocchio", size=chunks.CHUNK_SAMPLES):
    """Closed-loop inverse dynamics of a trajectory of `mech` with one engine.

    Args:
        mech: `Mechanism` (`load_mechanism`).
        traj: `Trajectory` of its actuated joints (``name_mot`` order).
        model: A registered engine name.
        size: Samples per chunk (`solve_states`).

    Returns:
        pandas.DataFrame with `output_columns(mech)`, one row per sample.

    Raises:
        TripteronRpsError: bad input, or a pose the engine cannot solve (located at the
            trajectory file and the first bad sample).
    """
    out = solve_states(mech, traj, model, size)[0]
    cols = output_columns(mech)
    bad = ~np.isfinite(out)
    if bad.any():
        row = int(np.argmax(bad.any(axis=1)))
        raise TripteronRpsError(f"model {model} produced a non-finite "
                                f"{cols[int(np.argmax(bad[row]))]}", file=traj.source or None,
                                t=float(traj.t[row]))
    return pd.DataFrame(out, columns=cols)


def indeterminate_columns(mech, model="pinocchio"):
    """Output columns that move along the null space of redundant closure rows."""
    return engine(model).indeterminate_columns(mech)
