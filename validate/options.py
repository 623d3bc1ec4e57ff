"""The researcher's options of the harness: which models, whose parameters, what to keep.

`add_arguments` adds them to the parser of `python -m validate` / `tripteron-rps validate`;
`from_args` turns them into a picklable `RunOptions` handed to every case (`--jobs`).
Paths are relative to the folder the harness is run in.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from tripteron_rps.errors import InputError

from .models import BUILTIN, ModelSpec, parse_model, parse_table, unique_names


@dataclass(frozen=True)
class RunOptions:
    """What every case needs to know beyond its trajectory file.

    Attributes:
        models: the model names picked by ``--models`` (None: every model).
        user: the researcher's models (``--model``, ``--table``), command-line order.
        params: a parameter yaml (``--params``) replacing the catalogue's, or None.
        checks: run the one-model checks (energy, forward, drift); False with ``--no-checks``.
        data_dir: where each model's table is written (``--keep-tables``), or None.
        progress: draw a progress bar inside the case (a terminal, one case at a time).
        pdf: write every figure as PDF beside the PNG.
        params_as_given: ``--params`` as typed (for messages).
    """

    models: tuple[str, ...] | None = None
    user: tuple[ModelSpec, ...] = field(default_factory=tuple)
    params: str | None = None
    checks: bool = True
    data_dir: str | None = None
    progress: bool = False
    pdf: bool = True
    params_as_given: str | None = None

    def wants(self, name):
        """Whether model `name` runs."""
        return self.models is None or name in self.models


def add_arguments(parser):
    """Add the model-selection and output options to the harness's argparse parser."""
    parser.add_argument("--model", action="append", default=[], metavar="[NAME=]MODULE:FUNCTION",
                        help="your Python model: FUNCTION(parameters or mechanism, trajectory) "
                        "returns a pandas.DataFrame with t and any of the output columns, at "
                        "least every act_* (docs/validating-your-model.md); MODULE is imported "
                        "from the current folder; NAME defaults to MODULE.FUNCTION (repeatable)")
    parser.add_argument("--table", action="append", default=[], metavar="NAME=FILE.csv",
                        help="a precomputed table (e.g. from MATLAB): t and any of the output "
                        "columns (docs/columns.md), at least every act_*, at the trajectory's "
                        "samples; needs exactly one trajectory (repeatable)")
    parser.add_argument("--models", default=None, metavar="A,B,...",
                        help="run only these models (of " + ", ".join(BUILTIN) + " and the "
                        "names of --model/--table); at least two")
    parser.add_argument("--params", default=None, metavar="FILE.yaml",
                        help="parameter file for the built-in models instead of the "
                        "catalogue's (every trajectory must be of its mechanism)")
    parser.add_argument("--keep-tables", action="store_true",
                        help="write each model's table to REPORTS/data/<trajectory>/<model>.csv")
    parser.add_argument("--no-checks", action="store_true",
                        help="compare the models only: skip the energy, forward-dynamics and "
                        "drift checks")


def from_args(args, n_trajectories, cwd=None):
    """RunOptions from parsed arguments; InputError on a bad option."""
    cwd = Path(cwd or os.getcwd())
    user = [parse_model(m, cwd) for m in args.model] + [parse_table(t, cwd) for t in args.table]
    unique_names(user)
    if args.table and n_trajectories != 1:
        raise InputError(f"--table gives one model's samples of one trajectory: name exactly "
                         f"one trajectory (got {n_trajectories})")
    models = None
    if args.models is not None:
        models = tuple(m.strip() for m in args.models.split(",") if m.strip())
        known = set(BUILTIN) | {u.name for u in user}
        unknown = [m for m in models if m not in known]
        if unknown:
            raise InputError(f"--models: unknown model(s) {', '.join(unknown)} (known: "
                             f"{', '.join([*BUILTIN, *(u.name for u in user)])})")
        if len(set(models)) < 2:
            raise InputError("--models: name at least two models (a comparison needs a pair)")
        user = [u for u in user if u.name in models]
    params = None
    if args.params is not None:
        path = cwd / args.params
        if not path.is_file():
            raise InputError("no such file (--params)", file=args.params)
        params = str(path.resolve())
    return RunOptions(models=models, user=tuple(user), params=params,
                      checks=not args.no_checks, params_as_given=args.params)
