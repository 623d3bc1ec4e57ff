"""Trajectory files (docs/architecture.md section 4): TOML expressions in `t` or CSV samples.

Both give a `Trajectory` of sample times and the input coordinates with their first and second
time derivatives: the Tripteron's end-effector position (X, Y, Z) [m], the 3-RPS leg lengths
(d1, d2, d3) [m], or the actuated joints of a mechanism folder (section 9), whose names the
caller passes as `coordinates` (rad or m).
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import files
from .columns import INPUTS
from .errors import InputError, shown
from .params import MAX_GRAVITY

MAX_SAMPLES = 200_000  # samples of one trajectory (before refine); models run in chunks (chunks.py)
_TOP_KEYS = {"mechanism", "description", "gravity", "time", "motion"}


@dataclass(frozen=True)
class Trajectory:
    """Samples of the input coordinates.

    Attributes:
        mechanism: ``"tripteron"``, ``"rps"`` or the name of a mechanism folder.
        names: The input names, ``("X", "Y", "Z")``, ``("d1", "d2", "d3")`` or the folder's
            actuated joints.
        t: Sample times [s], shape (N,), strictly increasing.
        q: Inputs [m or rad], shape (N, n).
        qd: First time derivatives [m/s or rad/s], shape (N, n).
        qdd: Second time derivatives [m/s^2 or rad/s^2], shape (N, n).
        gravity: The file's gravity magnitude [m/s^2], or None to use the parameter file's.
        source: The file it came from ("" when built in code).
        name: The file's stem.
        description: The file's description.
    """

    mechanism: str
    names: tuple
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    gravity: float | None = None
    source: str = ""
    name: str = ""
    description: str = ""

    @classmethod
    def from_arrays(cls, mechanism, t, q, qd, qdd, *, gravity=None, name="arrays", names=None):
        """Build a trajectory from arrays (t (N,), q, qd, qdd (N, n)), checking them.

        `names` is required for a mechanism other than ``"tripteron"`` or ``"rps"``.
        """
        if names is None:
            if not isinstance(mechanism, str) or mechanism not in INPUTS:
                raise InputError(f"unknown mechanism {mechanism!r}")
            names = INPUTS[mechanism]
        names = _coordinate_names(names)
        t = np.asarray(t, dtype=float).reshape(-1)
        arrays = [np.asarray(a, dtype=float).reshape(t.size, len(names)) for a in (q, qd, qdd)]
        if t.size == 0:
            raise InputError("empty trajectory")
        if not all(np.isfinite(a).all() for a in [t, *arrays]):
            raise InputError("trajectory holds non-finite values")
        if np.any(np.diff(t) <= 0):
            raise InputError("time is not strictly increasing")
        return cls(mechanism, names, t, *arrays, gravity=gravity, name=name)

    def __len__(self):
        return self.t.size

    def effective_gravity(self, params):
        """The gravity magnitude to use [m/s^2]: the file's if set, else the parameter file's."""
        return params.gravity if self.gravity is None else self.gravity


def _coordinate_names(names):
    """The coordinate names as a tuple: strings, unique, not clashing with t or derivatives."""
    if isinstance(names, str) or not all(isinstance(n, str) and n for n in names):
        raise InputError(f"coordinate names must be non-empty strings, got {names!r}")
    names = tuple(names)
    columns = ["t", *names, *(n + "d" for n in names), *(n + "dd" for n in names)]
    if not names or len(set(columns)) != len(columns):
        raise InputError(f"coordinate names {', '.join(names)} are empty or clash with each "
                         "other's derivative columns (<name>d, <name>dd) or with t")
    return names


def peek_mechanism(path):
    """The mechanism a trajectory file names, without loading it.

    Args:
        path: a trajectory file.

    Returns:
        The TOML's ``mechanism`` value as written (``"tripteron"``, a catalogue name or a folder
        path, relative to the TOML file's folder), or None for a CSV or a TOML without it.

    Raises:
        InputError: unreadable or malformed TOML, or a ``mechanism`` that is not a string.
    """
    path = Path(path)
    if path.suffix.lower() != ".toml":
        return None
    text = files.read_text(path)
    return _mechanism_value(_parse_toml(path, text), text, path)


def load_trajectory(path, mechanism=None, *, coordinates=None, folder=None, refine=1):
    """Read a trajectory file.

    Args:
        path: A ``.toml`` (expressions) or ``.csv`` (samples) file.
        mechanism: ``"tripteron"`` or ``"rps"``, or None to take it from the file (a TOML's
            ``mechanism``, a CSV's columns); a file that says otherwise is an error. With
            `coordinates`: the name recorded in the trajectory (None: the TOML's value).
        coordinates: for a mechanism folder (section 9), its actuated joints in column order;
            the TOML's motion keys and the CSV's columns are these names.
        folder: with `coordinates`, the mechanism's folder: a TOML ``mechanism`` must then be
            `mechanism` or a path to this folder (relative to the TOML file's folder). None:
            the TOML's ``mechanism`` is not checked (the caller resolved it, `peek_mechanism`).
        refine: TOML only, a power of two: sample at ``step / refine`` over the same span
            (the harness's RK4 needs the half-step grid: ``refine=2`` gives every sample of
            ``refine=1``, bit for bit, and the mid-points).

    Returns:
        Trajectory.

    Raises:
        InputError: naming the file, and the line or sample time where known.
    """
    path = Path(path)
    if refine < 1 or refine & (refine - 1):
        raise ValueError(f"refine must be a power of two, got {refine}")
    if coordinates is not None:
        coordinates = _coordinate_names(coordinates)
    elif mechanism is not None and (not isinstance(mechanism, str) or mechanism not in INPUTS):
        raise InputError(f"unknown mechanism {mechanism!r} (tripteron or rps)", file=path)
    suffix = path.suffix.lower()
    if suffix == ".toml":
        text = files.read_text(path)
        return _load_toml(path, text, mechanism, (coordinates, folder), refine)
    if suffix == ".csv":
        from .trajectory_csv import load_csv

        return load_csv(path, mechanism, coordinates)
    files.open_regular(path, files.MAX_CSV_BYTES).close()  # a missing file is named as such
    raise InputError("unknown trajectory format (expected .toml or .csv)", file=path)


def _key_line(text, key):
    """1-based line where `key = ...` is written, or None."""
    pattern = re.compile(rf"^\s*[\"']?{re.escape(key)}[\"']?\s*=")
    for i, line in enumerate(text.splitlines(), start=1):
        if pattern.match(line):
            return i
    return None


def _number(value, what, path, line):
    if not isinstance(value, bool) and isinstance(value, int | float):
        try:
            if math.isfinite(value):
                return float(value)
        except OverflowError:  # an integer beyond float range
            pass
    raise InputError(f"{what} must be a finite number, got {shown(value)}", file=path, line=line)


def _parse_toml(path, text):
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"\(at line (\d+)", str(exc))
        raise InputError(f"malformed TOML: {str(exc).split(' (at')[0]}", file=path,
                         line=int(m.group(1)) if m else None) from None
    except ValueError as exc:  # an integer of more than 4300 digits
        raise InputError(f"malformed TOML: {exc}", file=path) from None
    except RecursionError:
        raise InputError("malformed TOML: arrays or tables nested too deeply", file=path) from None


def _mechanism_value(data, text, path):
    value = data.get("mechanism")
    if value is not None and (not isinstance(value, str) or not value.strip()):
        raise InputError(f"mechanism must be a name or a folder path (a string), got "
                         f"{shown(value)}", file=path, line=_key_line(text, "mechanism"))
    return value


def _load_toml(path, text, mechanism, generic, refine):
    data = _parse_toml(path, text)
    coordinates, folder = generic
    for key in data:
        if key not in _TOP_KEYS:
            raise InputError(f"unknown key {key!r} (allowed: {', '.join(sorted(_TOP_KEYS))})",
                             file=path, line=_key_line(text, key))
    file_mech = _mechanism_value(data, text, path)
    if coordinates is not None:
        mech, names = mechanism if mechanism is not None else (file_mech or ""), coordinates
        if folder is not None and file_mech not in (None, mechanism) and \
                not _same_folder(path.parent / file_mech, folder):
            raise InputError(f"file is for mechanism {file_mech!r}, not {mechanism!r} "
                             f"({folder})", file=path, line=_key_line(text, "mechanism"))
    else:
        mech = _builtin_mechanism(path, text, file_mech, mechanism)
        names = INPUTS[mech]
    gravity = data.get("gravity")
    if gravity is not None:
        line = _key_line(text, "gravity")
        gravity = _number(gravity, "gravity", path, line)
        if not 0.0 <= gravity <= MAX_GRAVITY:
            raise InputError(f"gravity is a magnitude in m/s^2 and must lie in [0, {MAX_GRAVITY:g}]"
                             f", got {gravity:g}", file=path, line=line)
    description = data.get("description", "")
    if not isinstance(description, str):
        raise InputError("description must be a string", file=path,
                         line=_key_line(text, "description"))
    t = _time_grid(path, text, data.get("time"), refine)
    motion = data.get("motion")
    if not isinstance(motion, dict):
        raise InputError("missing [motion] table" if motion is None else "motion must be a table",
                         file=path, line=_key_line(text, "motion"))
    for key in motion:
        if key not in names:
            raise InputError(f"unknown motion key {key!r} for {mech} (expected {', '.join(names)})",
                             file=path, line=_key_line(text, key))
    levels = [np.empty((t.size, len(names))) for _ in range(3)]
    for j, name in enumerate(names):
        if name not in motion:
            raise InputError(f"missing motion expression {name!r}", file=path)
        for arr, values in zip(levels, _motion(path, text, name, motion[name], t), strict=True):
            arr[:, j] = values
    return Trajectory(mech, names, t, *levels, gravity=gravity, source=str(path),
                      name=path.stem, description=description)


def _same_folder(a, b):
    try:
        return Path(a).resolve() == Path(b).resolve()
    except (OSError, ValueError):  # e.g. a NUL character in the name
        return False


def _builtin_mechanism(path, text, file_mech, mechanism):
    line = _key_line(text, "mechanism")
    if file_mech is not None and file_mech not in INPUTS:
        raise InputError(f"unknown mechanism {file_mech!r} (tripteron or rps; a mechanism "
                         "folder is run through its folder)", file=path, line=line)
    if file_mech is not None and mechanism is not None and file_mech != mechanism:
        raise InputError(f"file is for mechanism {file_mech!r}, not {mechanism!r}", file=path,
                         line=line)
    mech = file_mech or mechanism
    if mech is None:
        raise InputError("no mechanism: set mechanism = \"tripteron\" or \"rps\"", file=path)
    return mech


def _motion(path, text, name, source, t):
    """Value, first and second derivative of one motion expression at the times `t`."""
    from . import expr  # sympy: imported only for expressions

    line = _key_line(text, name)
    try:
        levels = expr.evaluate_with_derivatives(expr.parse(source), t)
    except expr.ExpressionError as exc:
        raise InputError(f"{name}: {exc}", file=path, line=line,
                         t=float(t[0]) if exc.everywhere else None) from None
    bad = ~np.isfinite(np.stack(levels))  # (level, sample)
    if bad.any():
        k = int(np.argmax(bad.any(axis=0)))  # the first bad sample, then its first bad level
        what = ("value", "first derivative", "second derivative")[int(np.argmax(bad[:, k]))]
        raise InputError(f"{name}: {what} is not finite or not real", file=path, line=line,
                         t=float(t[k]))
    return levels


def _time_grid(path, text, table, refine=1):
    """t_k = start + k step while t_k <= stop + 1e-9 step (computed, not accumulated)."""
    if not isinstance(table, dict):
        raise InputError("missing [time] table" if table is None else "time must be a table",
                         file=path, line=_key_line(text, "time"))
    vals = {}
    for key in ("start", "stop", "step"):
        if key not in table:
            raise InputError(f"[time] needs {key!r}", file=path)
        vals[key] = _number(table[key], f"time.{key}", path, _key_line(text, key))
    for key in table:
        if key not in vals:
            raise InputError(f"unknown key {key!r} in [time]", file=path, line=_key_line(text, key))
    start, stop, step = vals["start"], vals["stop"], vals["step"]
    if step <= 0:
        raise InputError(f"time.step must be > 0 s, got {step}", file=path,
                         line=_key_line(text, "step"))
    if stop < start:
        raise InputError(f"time.stop {stop} s is before time.start {start} s", file=path,
                         line=_key_line(text, "stop"))
    with np.errstate(over="ignore"):
        intervals = (stop - start) / step + 1e-9  # inf when the span overflows
    if not intervals < MAX_SAMPLES:
        shown = f"{math.floor(intervals) + 1}" if math.isfinite(intervals) else "too many"
        raise InputError(f"{shown} samples: more than the limit of {MAX_SAMPLES} (the harness's "
                         "time grows with the samples); use a larger step or a shorter span",
                         file=path,
                         line=_key_line(text, "step"))
    n = math.floor(intervals) * refine + 1
    # refine a power of two: step / refine is exact, so every coarse sample is bit-identical
    t = start + np.arange(n) * (step / refine)
    if not np.isfinite(t[-1]) or np.any(np.diff(t) <= 0):
        raise InputError(f"time.step {step:g} s is too small for times near {start:g} s: samples "
                         "coincide in double precision", file=path, line=_key_line(text, "step"))
    return t
