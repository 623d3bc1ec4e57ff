"""`solve`: one entry point for every model, returning the table of docs/columns.md."""

from __future__ import annotations

import importlib
from dataclasses import dataclass

import numpy as np
import pandas as pd

from . import chunks
from .blas import single_thread
from .choices import CORES, MODELS, VARIANTS
from .columns import COLUMNS
from .errors import InputError, TripteronRpsError

__all__ = ["CORES", "MODELS", "VARIANTS", "Solution", "solve", "solve_array", "solve_chunks",
           "solve_detailed"]
_ANALYTIC = {"tripteron": "tripteron_rps.tripteron.dynamics", "rps": "tripteron_rps.rps.dynamics"}


def _check(params, traj, model, variant):
    mech = traj.mechanism
    if params.mechanism != mech:
        raise InputError(f"parameters are for {params.mechanism!r}, the trajectory for {mech!r}",
                         file=traj.source or None)
    if model not in MODELS:
        raise InputError(f"unknown model {model!r} (one of {', '.join(MODELS)})")
    if variant not in VARIANTS:
        raise InputError(f"unknown variant {variant!r} (one of {', '.join(VARIANTS)})")
    if variant == "original" and (mech != "tripteron" or model == "analytic"):
        raise InputError("variant 'original' (the over-constrained Tripteron) exists only for the "
                         "Tripteron engines (--model pinocchio or mujoco)")


def _finite(out, traj, model):
    """Raise on the first non-finite entry of a model's table (its time and column named)."""
    # one reduction tells whether anything is non-finite (NaN and inf propagate through a sum);
    # only then locate the first bad entry
    bad = None if np.isfinite(out.sum()) else ~np.isfinite(out)
    if bad is not None and bad.any():
        row = int(np.argmax(bad.any(axis=1)))
        col = COLUMNS[traj.mechanism][int(np.argmax(bad[row]))]
        raise TripteronRpsError(f"model {model} produced a non-finite {col}",
                                file=traj.source or None, t=float(traj.t[row]))
    return out


def _engine_run(params, traj, model, variant):
    """(table, state names, state array (N, nq + 2 nv), one-line report) of an engine."""
    from .engines import state

    if model == "pinocchio":
        from .engines.pinocchio_engine import inverse as pinocchio

        res = pinocchio.solve_detailed(params, traj, variant)
        names, values = state.state_table(*state.pinocchio_names(res.model), res.q, res.v, res.a)
        return res.table, names, values, "pinocchio: " + res.summary()
    from .engines.mujoco_engine import inverse as mujoco

    table, rep = mujoco.solve_with_report(params, traj, variant)
    names, values = state.state_table(*state.mujoco_names(mujoco.engine(params, variant).m),
                                      rep["q"], rep["qd"], rep["qdd"])
    return table, names, values, mujoco.report_line(rep)


def piece_solver(params, model, variant):
    """``solve_piece(chunk, start) -> (table, end)`` of one model, for `chunks.run`.

    The analytical models have no state (end None); an engine's end state is the closed tree
    configuration of the chunk's last sample, the next chunk's start.
    """
    if model == "analytic":
        module = importlib.import_module(_ANALYTIC[params.mechanism])
        return lambda piece, start: (module.solve(params, piece), None)
    if model == "pinocchio":
        from .engines.pinocchio_engine import inverse as pinocchio

        def solve_pinocchio(piece, start):
            res = pinocchio.solve_detailed(params, piece, variant, start)
            return res.table, res.q[-1].copy()

        return solve_pinocchio
    from .engines.mujoco_engine import inverse as mujoco

    def solve_mujoco(piece, start):
        table, rep = mujoco.solve_with_report(params, piece, variant, start)
        return table, rep["q"][-1].copy()

    return solve_mujoco


def solve_chunks(params, traj, model="analytic", variant="modified",
                 size=chunks.CHUNK_SAMPLES):
    """`solve_array` chunk by chunk (`tripteron_rps.chunks`): yields (rows slice, table).

    Memory: one chunk's engine arrays, whatever the trajectory's length. The tables are
    those of `solve_array` (the same continuation, to round-off).

    Raises:
        TripteronRpsError: as `solve`, located in the trajectory's file, at the first bad
            sample (chunks are solved in order).
    """
    _check(params, traj, model, variant)
    solve_piece = piece_solver(params, model, variant)
    chunked = chunks.run(traj, solve_piece, size)
    while True:
        try:
            with single_thread():
                rows, out = next(chunked)
        except StopIteration:
            return
        except TripteronRpsError as exc:
            raise exc.located(file=traj.source or None) from None
        yield rows, _finite(out, chunks.piece(traj, rows.start, rows.stop), model)


def solve_array(params, traj, model="analytic", variant="modified", core="special"):
    """Like `solve`, but return the bare array, shape (N, len(COLUMNS[mechanism])).

    The special engines and the analytical models are solved in chunks (`solve_chunks`): the
    engines' per-sample arrays are those of one chunk. ``core="generic"`` solves the papers'
    section-9 folders with the generic engines (`mechanism.paper_columns`).
    """
    if core not in CORES:
        raise InputError(f"unknown core {core!r} (one of {', '.join(CORES)})")
    if core == "generic":
        _check(params, traj, model, variant)
        if model == "analytic":
            raise InputError("core 'generic' is an engine's: use --model pinocchio or mujoco")
        from .mechanism.paper_columns import solve_generic

        try:
            with single_thread():
                out = solve_generic(params, traj, model, variant)
        except TripteronRpsError as exc:
            raise exc.located(file=traj.source or None) from None
        return _finite(out, traj, model)
    parts = [out for _, out in solve_chunks(params, traj, model, variant)]
    return parts[0] if len(parts) == 1 else np.concatenate(parts, axis=0)


def solve(params, traj, model="analytic", variant="modified", core="special"):
    """Solve the inverse dynamics of a trajectory with one model.

    Args:
        params: `TripteronParams` or `RpsParams` (`load_params`).
        traj: `Trajectory` (`load_trajectory`) of the same mechanism.
        model: ``"analytic"`` (the paper's model, corrected), ``"pinocchio"`` or ``"mujoco"``.
        variant: ``"modified"`` (the paper's fully constrained Tripteron) or ``"original"``
            (the over-constrained Tripteron, engines only).
        core: Engines: ``"special"`` (the papers' engines, default) or ``"generic"`` (the
            generic core on the section-9 folder `models/<mech>/`, its columns mapped to
            these: `mechanism.paper_columns`; the same table to round-off).

    Returns:
        pandas.DataFrame with the columns of docs/columns.md, one row per sample.

    Raises:
        TripteronRpsError: bad input, or a pose outside the workspace / singular (its time and
            limb named).
    """
    return pd.DataFrame(solve_array(params, traj, model, variant, core),
                        columns=COLUMNS[traj.mechanism])


@dataclass(frozen=True)
class Solution:
    """One solve with what an engine found on the way (`solve_detailed`).

    Attributes:
        table: The section-5 table (`solve`'s).
        state: Engines: the tree state, columns ``q_<joint>``, ``qd_<joint>``, ``qdd_<joint>``
            (`tripteron_rps.engines.state`); None for the analytical model.
        report: Engines: one line on the closed-loop least-squares solve (rank and condition
            number of [S J_c^T], residuals); None for the analytical model.
    """

    table: pd.DataFrame
    state: pd.DataFrame | None
    report: str | None


def solve_detailed(params, traj, model="analytic", variant="modified"):
    """`solve` plus the engine's tree state and its least-squares report, from one solve.

    Args:
        params, traj, model, variant: As for `solve`.

    Returns:
        `Solution`.
    """
    _check(params, traj, model, variant)
    if model == "analytic":
        return Solution(solve(params, traj, model, variant), None, None)
    try:
        with single_thread():
            out, names, values, report = _engine_run(params, traj, model, variant)
    except TripteronRpsError as exc:
        raise exc.located(file=traj.source or None) from None
    table = pd.DataFrame(_finite(out, traj, model), columns=COLUMNS[traj.mechanism])
    return Solution(table, pd.DataFrame(values, columns=names), report)
