"""A researcher's own models in the harness: a Python function or a precomputed table.

- ``--model [NAME=]module:function``: ``function(mechanism, trajectory)`` returns a
  `pandas.DataFrame` with ``t`` and any subset of the output columns (docs/columns.md), at
  least every ``act_*``. For the built-in mechanisms the first argument is the parameters
  (`tripteron_rps.load_params`, or ``--params``); for a mechanism folder it is the
  `Mechanism`. The module is imported from the folder the harness is run in (a yaml's
  ``analytic:`` from the mechanism folder): the one place where a file's contents run as code,
  so only when named.
- ``--table NAME=FILE.csv``: the same columns computed elsewhere (e.g. MATLAB's
  ``writetable``), at the trajectory's samples.

Both are checked against the trajectory (sample count, times within `TIME_TOL`, input
columns) and the mechanism's columns; every problem is an `InputError` naming the file and
line (or the model), so the harness reports it as one ``error:`` line with exit status 2.
"""

from __future__ import annotations

import contextlib
import importlib
import re
import sys
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from tripteron_rps.errors import InputError, TripteronRpsError

BUILTIN = ("analytic", "pinocchio", "mujoco", "pinocchio-original", "mujoco-original")
TIME_TOL = 1e-9  # s: a table's time may differ from the trajectory's by MATLAB's printing only
INPUT_TOL = 1e-9  # m (or rad): likewise for the actuated positions a table repeats
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_.+-]*$")


@dataclass(frozen=True)
class ModelSpec:
    """A model of the researcher's, as named on the command line (picklable for `--jobs`).

    Attributes:
        name: The name in the reports (``model_a`` / ``model_b`` of results.csv).
        kind: ``"function"`` (module:function) or ``"table"`` (a CSV file).
        target: ``"module:function"``, or the CSV file's path as given.
        where: Absolute folder the module is imported from, or the CSV's absolute path.
    """

    name: str
    kind: str
    target: str
    where: str

    def describe(self):
        """One phrase for the report: where the model comes from."""
        kind = "Python" if self.kind == "function" else "table"
        return f"`{self.target}` ({kind})"


def _check_name(name, option):
    if not _NAME.match(name):
        raise InputError(f"{option}: model name {name!r}: use letters, digits, '_', '.', '-', "
                         "starting with a letter")
    if name in BUILTIN or name.endswith("-original"):
        raise InputError(f"{option}: model name {name!r} is taken by a built-in model "
                         f"({', '.join(BUILTIN)}) or ends in '-original'")
    return name


def parse_model(text, cwd):
    """``[NAME=]module:function`` -> ModelSpec (NAME defaults to ``module.function``)."""
    name, _, target = text.rpartition("=") if "=" in text else ("", "", text)
    module, sep, function = target.partition(":")
    if not sep or not module or not function or not all(
            p.isidentifier() for p in [*module.split("."), function]):
        raise InputError(f"--model {text!r}: expected [NAME=]module:function, e.g. "
                         "my_model:solve (my_model.py in the folder you run from)")
    name = _check_name(name or f"{module}.{function}", "--model")
    return ModelSpec(name, "function", target, str(Path(cwd).resolve()))


def parse_table(text, cwd):
    """``NAME=FILE.csv`` -> ModelSpec; FILE relative to `cwd`."""
    name, sep, file = text.partition("=")
    if not sep or not name or not file:
        raise InputError(f"--table {text!r}: expected NAME=FILE.csv, e.g. matlab=forces.csv")
    _check_name(name, "--table")
    path = Path(cwd) / file
    if not path.is_file():
        raise InputError("no such file (--table)", file=file)
    return ModelSpec(name, "table", file, str(path.resolve()))


def unique_names(specs):
    """Raise when two models share a name."""
    seen = set()
    for s in specs:
        if s.name in seen:
            raise InputError(f"two models are named {s.name!r}: give one NAME= to --model/--table")
        seen.add(s.name)


@contextlib.contextmanager
def _on_path(folder):
    sys.path.insert(0, folder)
    try:
        yield
    finally:
        with contextlib.suppress(ValueError):
            sys.path.remove(folder)


def _user_frame(exc, folder):
    """The innermost traceback frame inside `folder` (the researcher's file), or None."""
    frames = [f for f in traceback.extract_tb(exc.__traceback__)
              if Path(f.filename).resolve().is_relative_to(folder)]
    return frames[-1] if frames else None


def _import(spec):
    module_name, function = spec.target.split(":")
    top = module_name.split(".")[0]
    old = sys.modules.get(top)
    # a module of the same name imported earlier from elsewhere (another run in this process)
    if old is not None and not str(Path(getattr(old, "__file__", "") or "/").resolve()
                                   ).startswith(spec.where):
        for key in [k for k in sys.modules if k == top or k.startswith(top + ".")]:
            del sys.modules[key]
    try:
        with _on_path(spec.where):
            module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name in (top, module_name):
            raise InputError(f"--model {spec.target}: no module {module_name!r} in {spec.where} "
                             "(run from the folder that holds it)") from None
        raise _located(spec, exc, "importing it raised") from None
    except Exception as exc:
        raise _located(spec, exc, "importing it raised") from None
    fn = getattr(module, function, None)
    if not callable(fn):
        raise InputError(f"--model {spec.target}: {module_name} has no function {function!r}",
                         file=getattr(module, "__file__", None))
    return module, fn


def _located(spec, exc, what):
    frame = _user_frame(exc, Path(spec.where))
    message = f"model {spec.name} ({spec.target}): {what} {type(exc).__name__}: {exc}"
    if frame is None:
        return InputError(message)
    return InputError(message, file=frame.filename, line=frame.lineno)


def run_function(spec, mechanism, traj):
    """Call a ``module:function`` model; returns its DataFrame (not yet checked)."""
    module, fn = _import(spec)
    try:
        with _on_path(spec.where):
            out = fn(mechanism, traj)
    except TripteronRpsError:
        raise
    except Exception as exc:
        raise _located(spec, exc, "raised") from None
    if not isinstance(out, pd.DataFrame):
        raise InputError(f"model {spec.name} ({spec.target}) returned {type(out).__name__}, "
                         "not a pandas.DataFrame", file=getattr(module, "__file__", None))
    return out, getattr(module, "__file__", None)


def read_table(spec):
    """Read a ``--table`` CSV into a DataFrame of strings-checked floats (line-located errors)."""
    path = Path(spec.where)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read: {exc}", file=spec.target) from None
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise InputError("empty table: expected a header row (t, act_..., see docs/columns.md)",
                         file=spec.target, line=1)
    header = [c.strip().strip('"') for c in lines[0].split(",")]
    rows = []
    for k, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        cells = line.split(",")
        if len(cells) != len(header):
            raise InputError(f"{len(cells)} fields, the header has {len(header)}",
                             file=spec.target, line=k)
        values = []
        for name, cell in zip(header, cells, strict=True):
            try:
                value = float(cell)
            except ValueError:
                raise InputError(f"column {name}: {cell.strip()!r} is not a number",
                                 file=spec.target, line=k) from None
            if not np.isfinite(value):
                raise InputError(f"column {name}: {cell.strip()} is not finite",
                                 file=spec.target, line=k)
            values.append(value)
        rows.append((k, values))
    frame = pd.DataFrame([v for _, v in rows], columns=header, dtype=float)
    frame.attrs["lines"] = [k for k, _ in rows]
    return frame


def check_frame(frame, columns, inputs, traj, where, model):
    """Check a model's table against the trajectory; return (array, provided columns).

    Args:
        frame: the model's DataFrame.
        columns: the mechanism's output columns (section 5 or 9 of the design, docs/columns.md).
        inputs: the actuated-position columns, compared with the trajectory's ``q``.
        traj: the trajectory (``t`` (N,), ``q`` (N, n)).
        where: the file to name in errors (the table, or the model's module).
        model: the model's name.

    Returns:
        (array (N, len(columns)) with NaN in the columns the model left out, tuple of the
        columns it provides besides ``t``, in `columns` order).
    """
    lines = frame.attrs.get("lines")
    is_table = lines is not None

    def line_of(k):
        return lines[k] if is_table else None

    header_line = 1 if is_table else None
    names = [str(c) for c in frame.columns]
    for j, name in enumerate(names):
        if not name.strip() or name.startswith("Unnamed:"):
            raise InputError(f"column {j + 1} of model {model} has no name (an index column? "
                             "write the table without one, e.g. to_csv(index=False))",
                             file=where, line=header_line)
        if name not in columns:
            raise InputError(f"unknown column {name!r} (column {j + 1}) in model {model}; the "
                             "columns are listed in docs/columns.md", file=where, line=header_line)
        if names.count(name) > 1:
            raise InputError(f"column {name!r} appears twice in model {model}", file=where,
                             line=header_line)
    acts = [c for c in columns if c.startswith("act_")]
    missing = [c for c in ["t", *acts] if c not in names]
    if missing:
        raise InputError(f"model {model} lacks the column(s) {', '.join(missing)} (t and every "
                         "act_* are required)", file=where, line=header_line)
    try:
        data = frame.to_numpy(dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"model {model}: a column is not numeric ({exc})", file=where) from None
    n, m = len(frame), len(traj.t)
    if n != m:
        line = (lines[m] if n > m else (lines[-1] if lines else header_line)) if is_table else None
        raise InputError(f"model {model} has {n} samples, the trajectory "
                         f"{Path(traj.source).name or traj.name} has {m}", file=where, line=line)
    bad = ~np.isfinite(data)
    if bad.any():
        k, j = np.argwhere(bad)[0]
        raise InputError(f"model {model}: column {names[j]} is not finite", file=where,
                         line=line_of(k), t=float(traj.t[k]))
    t = data[:, names.index("t")]
    off = np.abs(t - traj.t) > TIME_TOL
    if off.any():
        k = int(np.argmax(off))
        raise InputError(f"model {model}: t = {float(t[k])!r} s at sample {k}, the trajectory "
                         f"has {float(traj.t[k])!r} s (tolerance {TIME_TOL:g} s)", file=where,
                         line=line_of(k))
    for i, name in enumerate(inputs):
        if name in names:
            off = np.abs(data[:, names.index(name)] - traj.q[:, i]) > INPUT_TOL
            if off.any():
                k = int(np.argmax(off))
                raise InputError(f"model {model}: {name} differs from the trajectory's by more "
                                 f"than {INPUT_TOL:g} (not the same motion)", file=where,
                                 line=line_of(k), t=float(traj.t[k]))
    full = np.full((m, len(columns)), np.nan)
    index = {c: i for i, c in enumerate(columns)}
    for j, name in enumerate(names):
        full[:, index[name]] = data[:, j]
    full[:, index["t"]] = traj.t
    provided = tuple(c for c in columns if c in names and c != "t")
    return full, provided


def user_table(spec, mechanism, traj, columns, inputs):
    """Run or read one model of the researcher's; returns (array, provided columns)."""
    if spec.kind == "table":
        return check_frame(read_table(spec), columns, inputs, traj, spec.target, spec.name)
    frame, module_file = run_function(spec, mechanism, traj)
    frame = frame.copy()
    frame.attrs.pop("lines", None)
    return check_frame(frame, columns, inputs, traj, module_file or spec.target, spec.name)


def left_out(groups, provided):
    """The columns a model left out, by quantity group: {group: "all" | [columns]}."""
    have = set(provided)
    out = {}
    for group, cols in groups.items():
        gone = [c for c in cols if c not in have]
        if gone:
            out[group] = "all" if len(gone) == len(cols) else gone
    return out


def describe_left_out(gone):
    """``ul_force, le_moment (all); pu_force: pu_x_fx, ...`` or ``nothing``."""
    if not gone:
        return "nothing"
    whole = [g for g, v in gone.items() if v == "all"]
    parts = [", ".join(whole) + " (all columns)"] if whole else []
    parts += [f"{g}: {', '.join(v)}" for g, v in gone.items() if v != "all"]
    return "; ".join(parts)
