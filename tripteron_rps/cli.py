"""The `tripteron-rps` command (ARCHITECTURE.md section 6)."""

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
    p.add_argument("mechanism", help="tripteron, rps, a catalogue name (models/<name>/) or a "
                   "mechanism folder (robot.yaml + URDF, ARCHITECTURE.md section 9)")
    p.add_argument("trajectory", help="trajectory file (.toml expressions or .csv samples)")
    p.add_argument("--out", required=True, help="output CSV (ARCHITECTURE.md section 5 columns)")
    p.add_argument("--model", default=None,
                   help=f"{', '.join(MODELS)} (default analytic; pinocchio for a mechanism folder)")
    p.add_argument("--variant", choices=VARIANTS, default="modified")
    p.add_argument("--params", default=None,
                   help="parameter yaml (default: models/<mechanism>.yaml)")
    p.add_argument("--report", action="store_true",
                   help="engines: print the closed-loop least-squares report (rank and condition "
                   "number of [S J_c^T], closure residual) on stderr")
    c = sub.add_parser("check", help="what the engines see in a mechanism folder (section 9)")
    c.add_argument("mechanism", help="catalogue name or mechanism folder")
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


def _solve_mechanism(args):
    """`solve MECHANISM_FOLDER TRAJ`: a section-9 mechanism with a generic engine."""
    from .engines.registry import solve_mechanism
    from .mechanism.description import load_mechanism
    from .mechanism.motion import load_motion

    mech = load_mechanism(args.mechanism)
    if args.variant != "modified" or args.params is not None or args.report:
        raise TripteronRpsError("--variant, --params and --report apply to tripteron and rps "
                                "only")
    traj = load_motion(args.trajectory, mech)
    table = solve_mechanism(mech, traj, model=args.model or "pinocchio")
    write_csv_atomic(table, args.out)
    return 0


def main(argv=None):
    """Run the command line; returns the exit status (0 ok, 2 bad input)."""
    args = _parser().parse_args(argv)
    warnings.showwarning = _warning_line
    if args.command == "check":
        from .check import check

        return check(args.mechanism, sys.stdout, sys.stderr)
    try:
        if args.mechanism not in ("tripteron", "rps"):
            return _solve_mechanism(args)
        args.model = args.model or "analytic"
        if args.model not in MODELS:
            raise TripteronRpsError(f"unknown model {args.model!r} (one of {', '.join(MODELS)})")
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
