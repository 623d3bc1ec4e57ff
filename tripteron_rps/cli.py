"""The `tripteron-rps` command (ARCHITECTURE.md section 6)."""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

from .api import MODELS, VARIANTS, solve
from .errors import TripteronRpsError, install_warning_lines, one_line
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


class _Parser(argparse.ArgumentParser):
    """argparse with its errors as one ``error: MESSAGE`` line and exit status 2."""

    def error(self, message):
        self.exit(2, f"error: {self.prog}: {' '.join(message.split())}\n")


def _parser():
    parser = _Parser(prog="tripteron-rps", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("solve", help="inverse dynamics of one trajectory with one model")
    p.add_argument("mechanism", choices=("tripteron", "rps"))
    p.add_argument("trajectory", help="trajectory file (.toml expressions or .csv samples)")
    p.add_argument("--out", required=True, help="output CSV (ARCHITECTURE.md section 5 columns)")
    p.add_argument("--model", choices=MODELS, default="analytic")
    p.add_argument("--variant", choices=VARIANTS, default="modified")
    p.add_argument("--params", default=None,
                   help="parameter yaml (default: models/<mechanism>.yaml)")
    p.add_argument("--report", action="store_true",
                   help="engines: print the closed-loop least-squares report (rank and condition "
                   "number of [S J_c^T], closure residual) on stderr")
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


def main(argv=None):
    """Run the command line; returns the exit status (0 ok, 2 bad input)."""
    args = _parser().parse_args(argv)
    install_warning_lines(context=args.trajectory)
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
    except (ValueError, ArithmeticError, RecursionError, MemoryError) as exc:
        # a library's own error on input it cannot handle (numpy, scipy, sympy, the engines)
        print(f"error: {args.trajectory}: {one_line(exc)}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
