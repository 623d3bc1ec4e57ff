"""The `tripteron-rps` command: solve, validate (the columns: docs/columns.md)."""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import warnings
from pathlib import Path

from .api import MODELS, VARIANTS, solve
from .errors import TripteronRpsError
from .params import load_params
from .trajectory import load_trajectory


def write_csv_atomic(table, out):
    """Write a table as CSV at full precision; the file appears only once it is complete."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    try:
        with os.fdopen(fd, "w", newline="") as f:
            table.to_csv(f, index=False, float_format="%.17g")
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _parser():
    parser = argparse.ArgumentParser(prog="tripteron-rps", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("solve", help="inverse dynamics of one trajectory with one model")
    p.add_argument("mechanism", choices=("tripteron", "rps"))
    p.add_argument("trajectory", help="trajectory file (.toml expressions or .csv samples)")
    p.add_argument("--out", required=True, help="output CSV (the columns: docs/columns.md)")
    p.add_argument("--model", choices=MODELS, default="analytic")
    p.add_argument("--variant", choices=VARIANTS, default="modified")
    p.add_argument("--params", default=None,
                   help="parameter yaml (default: models/<mechanism>.yaml)")
    p.add_argument("--report", action="store_true",
                   help="engines: print the closed-loop least-squares report (rank and condition "
                   "number of [S J_c^T], closure residual) on stderr")
    sub.add_parser("validate", add_help=False,
                   help="compare models (yours too: --model, --table) and gate them; the same "
                   "harness as `python -m validate` (tripteron-rps validate --help)")
    return parser


def engine_report(params, traj, model, variant):
    """One line on the engine's closed-loop solve: rank, condition number, residuals."""
    if model == "pinocchio":
        from .engines import pinocchio

        return "pinocchio: " + pinocchio.solve_detailed(params, traj, variant).summary()
    from .engines import mujoco

    _, rep = mujoco.solve_with_report(params, traj, variant)
    return (f"mujoco: [S J_c^T] rank {int(rep['rank'].min())}..{int(rep['rank'].max())}; "
            f"cond <= {rep['cond'].max():.3g}; least-squares residual <= {rep['lsq'].max():.1e}; "
            f"closure residual <= {rep['residual'].max():.1e}")


def _warning_line(message, category, filename, lineno, file=None, line=None):
    print(f"warning: {message}", file=sys.stderr)


def main(argv=None):
    """Run the command line; returns the exit status (0 ok, 1 a gate fails, 2 bad input)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["validate"]:
        # the harness (the `validate` package installed beside this one); imported only here:
        # the library never imports it
        from validate.__main__ import main as validate_main

        return validate_main(argv[1:], prog="tripteron-rps validate")
    args = _parser().parse_args(argv)
    warnings.showwarning = _warning_line
    try:
        params = load_params(args.params or args.mechanism)
        if params.mechanism != args.mechanism:
            raise TripteronRpsError(f"parameter file is for {params.mechanism!r}",
                                    file=args.params)
        traj = load_trajectory(args.trajectory, mechanism=args.mechanism)
        table = solve(params, traj, model=args.model, variant=args.variant)
        write_csv_atomic(table, args.out)
        if args.report and args.model != "analytic":
            print(f"info: {engine_report(params, traj, args.model, args.variant)}",
                  file=sys.stderr)
    except TripteronRpsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: {exc.filename or args.out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
