"""CSV trajectories (docs/architecture.md section 4): a header row, then one sample a row.

The file is read as a stream (`files.iter_lines`) and only the columns a trajectory uses are
kept, so memory stays at 8 bytes per kept cell whatever the file holds. The output columns of a
model (section 5, section 9) are ignored with one warning, so that `solve`'s own output reads
back as a trajectory; any other column is an error.
"""

from __future__ import annotations

import array
import csv
import re
import warnings

import numpy as np

from . import files
from .columns import INPUTS, is_output_column
from .errors import InputError, InputWarning
from .trajectory import MAX_SAMPLES, Trajectory

MIN_SPACING = 1e-9  # [s] closest two samples may be (closer ones leave derivatives meaningless)
_SUFFIXES = {"q": "", "qd": "d", "qdd": "dd"}
_LEVEL_NAMES = {"qd": "first derivatives", "qdd": "second derivatives"}
_GENERIC_OUTPUT = re.compile(r"^(lock_.+|.+_(fx|fy|fz|mx|my|mz))$")  # section 9 output columns


def load_csv(path, mechanism, coordinates):
    """Read a CSV trajectory; the arguments are those of `load_trajectory`."""
    reader = csv.reader(files.iter_lines(path))
    try:
        return _read(path, reader, mechanism, coordinates)
    except csv.Error as exc:
        message = str(exc)
        if "new-line character" in message:  # a bare CR, the old Mac line end
            message = "a line end (CR) inside an unquoted field; line ends must be LF or CRLF"
        raise InputError(f"malformed CSV: {message}", file=path, line=reader.line_num) from None


def _mechanism(path, header, mechanism, coordinates):
    if coordinates is not None:
        return mechanism or "", coordinates
    inferred = [m for m, names in INPUTS.items() if set(names) & set(header)]
    mech = mechanism or (inferred[0] if len(inferred) == 1 else None)
    if mech is None:
        raise InputError("cannot tell the mechanism from the columns (need X, Y, Z or d1, d2, d3)",
                         file=path, line=1)
    return mech, INPUTS[mech]


def _is_output(column, mech, names, generic):
    if generic:
        return column in {f"act_{n}" for n in names} or bool(_GENERIC_OUTPUT.match(column))
    return is_output_column(mech, column)


def _columns(path, header, mech, names, generic):
    """The kept columns (t, then each whole derivative level given) and the ignored ones."""
    groups = {lv: [n + suffix for n in names] for lv, suffix in _SUFFIXES.items()}
    allowed = {"t", *(c for cols in groups.values() for c in cols)}
    ignored = []
    for col in header:
        if col not in allowed:
            if not _is_output(col, mech, names, generic):
                hint = "; cells are separated by commas" if ";" in col or "\t" in col else ""
                raise InputError(f"unknown column {col!r} for {mech or 'these coordinates'} "
                                 f"(expected t, {', '.join(names)} and their derivatives{hint})",
                                 file=path, line=1)
            ignored.append(col)
    for col in ["t", *names]:
        if col not in header:
            raise InputError(f"missing column {col!r}", file=path, line=1)
    levels = ["q"]
    for level in ("qd", "qdd"):
        present = [c for c in groups[level] if c in header]
        if present and len(present) != len(names):
            missing = [c for c in groups[level] if c not in header]
            raise InputError(f"partial derivative group: missing {', '.join(missing)}",
                             file=path, line=1)
        if present:
            levels.append(level)
    if ignored:
        shown = ", ".join(ignored[:4]) + (", ..." if len(ignored) > 4 else "")
        warnings.warn(InputWarning(f"{path}: ignoring {len(ignored)} output column(s) ({shown}): "
                                   "a trajectory is t, the inputs and their derivatives"),
                      stacklevel=4)
    kept = ["t", *(c for lv in levels for c in groups[lv])]
    return kept, levels


def _read(path, reader, mechanism, coordinates):
    header = next(reader, None)
    if header is None or not any(cell.strip() for cell in header):
        raise InputError("empty file: expected a header row", file=path, line=1)
    header = [cell.strip() for cell in header]
    if len(set(header)) != len(header):
        raise InputError("duplicate column in the header", file=path, line=1)
    mech, names = _mechanism(path, header, mechanism, coordinates)
    kept, levels = _columns(path, header, mech, names, coordinates is not None)
    index = [header.index(c) for c in kept]
    values, lines = array.array("d"), array.array("q")
    width = len(header)
    for row in reader:
        if not row or len(row) == 1 and not row[0].strip():  # a blank line
            continue
        if len(row) != width:
            raise InputError(f"expected {width} cells, got {len(row)}", file=path,
                             line=reader.line_num)
        if len(lines) == MAX_SAMPLES:
            raise InputError(f"more than the limit of {MAX_SAMPLES} samples", file=path,
                             line=reader.line_num)
        try:
            values.extend([float(row[j]) for j in index])
        except ValueError:
            for j in index:
                _number(path, reader.line_num, header[j], row[j])
        lines.append(reader.line_num)
    if not lines:
        raise InputError("no samples after the header", file=path, line=1)
    data = np.frombuffer(values, dtype=float).reshape(len(lines), len(kept)).copy()
    finite = np.isfinite(data)
    if not finite.all():
        k, j = np.argwhere(~finite)[0]
        raise InputError(f"column {kept[j]!r}: {str(data[k, j])!r} is not finite", file=path,
                         line=lines[k])
    t = data[:, 0]
    gaps = np.diff(t)
    bad = np.flatnonzero(gaps < MIN_SPACING)
    if bad.size:
        k = bad[0] + 1
        what = ("time is not strictly increasing" if gaps[k - 1] <= 0 else
                f"samples closer than {MIN_SPACING:g} s")
        raise InputError(f"{what} (t={float(t[k])!r} s after {float(t[k - 1])!r} s)", file=path,
                         line=lines[k])
    n = len(names)
    arrays = {lv: data[:, 1 + i * n:1 + (i + 1) * n] for i, lv in enumerate(levels)}
    missing = [lv for lv in ("qd", "qdd") if lv not in arrays]
    if missing:
        arrays.update(_spline_derivatives(path, t, arrays["q"], lines, missing))
    return Trajectory(mech, names, t, arrays["q"], arrays["qd"], arrays["qdd"], gravity=None,
                      source=str(path), name=path.stem)


def _number(path, line, column, cell):
    """Raise the error for a cell that is not a number."""
    try:
        float(cell)
    except ValueError:
        shown = cell.strip() if len(cell) <= 40 else cell.strip()[:40] + "..."
        raise InputError(f"column {column!r}: {shown!r} is not a number", file=path,
                         line=line) from None


def _spline_derivatives(path, t, q, lines, missing):
    """First and second derivatives of a quintic not-a-knot spline through the positions."""
    if t.size < 6:
        raise InputError(f"{t.size} samples: at least 6 are needed to fit the missing "
                         "derivatives with a quintic spline", file=path)
    from scipy.interpolate import make_interp_spline

    try:
        with np.errstate(all="ignore"):
            spline = make_interp_spline(t, q, k=5, axis=0)
            out = {"qd": spline(t, 1), "qdd": spline(t, 2)}
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        raise InputError(f"cannot fit a quintic spline to the positions: {exc}",
                         file=path) from None
    for lv in ("qd", "qdd"):
        bad = ~np.isfinite(out[lv]).all(axis=1)
        if bad.any():
            k = int(np.argmax(bad))
            raise InputError(f"the {_LEVEL_NAMES[lv]} of the quintic spline through the positions "
                             "are not finite here (samples too close together for their values)",
                             file=path, line=lines[k])
    warnings.warn(InputWarning(f"{path}: {' and '.join(_LEVEL_NAMES[lv] for lv in missing)} not "
                               "given; computed from a quintic spline fitted to the positions"),
                  stacklevel=4)
    return {lv: out[lv] for lv in missing}
