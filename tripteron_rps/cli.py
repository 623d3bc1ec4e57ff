"""The `tripteron-rps` command: solve, check, validate (the columns: docs/columns.md).

Only argparse and light modules are imported at the top: numpy, pandas, sympy and the engines
load when a command runs, so that ``--help`` and usage errors return at once.
"""

from __future__ import annotations

import argparse
import os
import sys

from .choices import CORES, MODELS, VARIANTS
from .errors import TripteronRpsError, install_warning_lines, one_line
from .output import FULL_PRECISION


class _Parser(argparse.ArgumentParser):
    """argparse with its errors as one ``error: MESSAGE`` line and exit status 2."""

    def error(self, message):
        self.exit(2, f"error: {self.prog}: {' '.join(message.split())}\n")


def _precision(text):
    """The type of --precision: significant digits, 1 to 17."""
    try:
        n = int(text)
    except ValueError:
        n = 0
    if not 1 <= n <= FULL_PRECISION:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number from 1 to 17")
    return n


def _parser():
    parser = _Parser(prog="tripteron-rps", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("solve", help="inverse dynamics of one trajectory with one model")
    p.add_argument("mechanism", help="tripteron, rps, a catalogue name (models/<name>/) or a "
                   "mechanism folder (robot.yaml + URDF, docs/mechanisms.md)")
    p.add_argument("trajectory", help="trajectory file (.toml expressions or .csv samples)")
    p.add_argument("--out", required=True,
                   help="output CSV (the columns: docs/columns.md); '-' for stdout")
    p.add_argument("--model", default=None,
                   help=f"{', '.join(MODELS)} (default analytic; pinocchio for a mechanism folder)")
    p.add_argument("--variant", choices=VARIANTS, default="modified")
    p.add_argument("--core", choices=CORES, default="special",
                   help="engines: special (the papers' engines, default: faster) or generic (the "
                   "generic core on the section-9 folder models/<mechanism>/, the same table)")
    p.add_argument("--params", default=None,
                   help="parameter yaml (default: models/<mechanism>/<mechanism>.yaml)")
    p.add_argument("--precision", type=_precision, default=FULL_PRECISION, metavar="N",
                   help="significant digits of the numbers written (default 17: full, "
                   "every value reads back exactly)")
    p.add_argument("--state", action="store_true",
                   help="engines: add the tree state the engine solved, columns q_<joint>, "
                   "qd_<joint>, qdd_<joint> (rad or m, per s, per s^2)")
    p.add_argument("--report", action="store_true",
                   help="engines: print the closed-loop least-squares report (rank and condition "
                   "number of [S J_c^T], closure residual) on stderr")
    c = sub.add_parser("check", help="what the engines see in a mechanism folder")
    c.add_argument("mechanism", help="catalogue name or mechanism folder")
    sub.add_parser("validate", add_help=False,
                   help="compare models (yours too: --model, --table) and gate them; the same "
                   "harness as `python -m validate` (tripteron-rps validate --help)")
    return parser


def _solve_mechanism(args):
    """`solve MECHANISM_FOLDER TRAJ`: a mechanism folder solved by a generic engine."""
    from .engines.registry import solve_mechanism
    from .mechanism.description import load_mechanism
    from .mechanism.motion import load_motion

    mech = load_mechanism(args.mechanism)
    if (args.variant != "modified" or args.params is not None or args.report or args.state
            or args.core != "special"):
        raise TripteronRpsError("--variant, --params, --core, --report and --state apply to "
                                "tripteron and rps only")
    traj = load_motion(args.trajectory, mech)
    return solve_mechanism(mech, traj, model=args.model or "pinocchio")


def _solve(args):
    """The `solve` command: returns the table to write (section 5, then --state's columns)."""
    from . import progress
    from .api import solve, solve_detailed
    from .params import load_params
    from .trajectory import load_trajectory

    if args.mechanism not in ("tripteron", "rps"):
        return _solve_mechanism(args)
    args.model = args.model or "analytic"
    if args.model not in MODELS:
        raise TripteronRpsError(f"unknown model {args.model!r} (one of {', '.join(MODELS)})")

    if args.core == "generic" and (args.model == "analytic" or args.state or args.report):
        raise TripteronRpsError("--core generic: an engine's table only (--model pinocchio or "
                                "mujoco, without --state or --report)")
    if args.state and args.model == "analytic":
        raise TripteronRpsError("--state: the analytical models give no engine tree state; "
                                "use --model pinocchio or --model mujoco")
    params = load_params(args.params or args.mechanism)
    if params.mechanism != args.mechanism:
        raise TripteronRpsError(f"parameter file is for {params.mechanism!r}", file=args.params)
    traj = load_trajectory(args.trajectory, mechanism=args.mechanism)
    with progress.bars(sys.stderr.isatty()):
        if args.model == "analytic" or not (args.state or args.report):
            return solve(params, traj, model=args.model, variant=args.variant, core=args.core)
        sol = solve_detailed(params, traj, model=args.model, variant=args.variant)
    if args.report:
        print(f"info: {sol.report}", file=sys.stderr)
    if not args.state:
        return sol.table
    import pandas as pd

    return pd.concat([sol.table, sol.state], axis=1)


def main(argv=None):
    """Run the command line; returns the exit status (0 ok, 1 a gate fails, 2 bad input)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["validate"]:
        # the harness (the `validate` package installed beside this one); imported only here:
        # the library never imports it
        from validate.__main__ import main as validate_main

        return validate_main(argv[1:], prog="tripteron-rps validate")
    args = _parser().parse_args(argv)
    install_warning_lines(context=getattr(args, "trajectory", None))
    if args.command == "check":
        from .check import check

        return check(args.mechanism, sys.stdout, sys.stderr)
    from .output import sigterm_raises

    with sigterm_raises():
        return _run(args)


def _run(args):
    from .output import Terminated, check_not_input, write_table

    try:
        inputs = (args.trajectory, args.params)
        if args.out != "-":
            check_not_input(args.out, inputs)  # before the work, not after
        write_table(_solve(args), args.out, inputs=inputs, precision=args.precision)
    except TripteronRpsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `--out - | head`: the reader left; Python's documented recipe
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except OSError as exc:
        print(f"error: {exc.filename or args.out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except (ValueError, ArithmeticError, RecursionError, MemoryError) as exc:
        # a library's own error on input it cannot handle (numpy, scipy, sympy, the engines)
        print(f"error: {args.trajectory}: {one_line(exc)}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, Terminated) as exc:
        print(f"error: {args.out}: interrupted ({exc or 'SIGINT'}); nothing written",
              file=sys.stderr)
        return 130 if isinstance(exc, KeyboardInterrupt) else 143
    return 0


if __name__ == "__main__":
    sys.exit(main())
