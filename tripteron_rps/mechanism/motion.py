"""Trajectories of a section-9 mechanism: the actuated joints' motion (``name_mot`` order).

`load_motion` calls the trajectory loader with the mechanism's coordinate names where the
loader accepts them (``coordinates=``); otherwise it reads the section-4 formats itself,
restricted to what a generic mechanism needs: a TOML ``[time]`` grid and ``[motion]``
expressions keyed by the ``name_mot`` joints, or a CSV with ``t``, the joints and both
derivative groups (``<joint>d``, ``<joint>dd``).
"""

from __future__ import annotations

import inspect
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd

from .. import expr
from .. import trajectory as trajectory_module
from ..errors import InputError
from ..trajectory import Trajectory


def _frame(mech, t, q, qd, qdd, path, gravity=None, description=""):
    for name, arr in (("t", t), ("positions", q), ("velocities", qd), ("accelerations", qdd)):
        if not np.isfinite(arr).all():
            raise InputError(f"{name} hold non-finite values", file=path)
    if t.size == 0:
        raise InputError("no samples", file=path)
    if np.any(np.diff(t) <= 0):
        raise InputError("time is not strictly increasing", file=path)
    return Trajectory(mech.name, tuple(mech.actuated), t, q, qd, qdd, gravity=gravity,
                      source=str(path), name=Path(path).stem, description=description)


def _toml(path, text, mech):
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"malformed TOML: {exc}", file=path) from None
    line = trajectory_module._key_line
    for key in data:
        if key not in ("mechanism", "description", "gravity", "time", "motion"):
            raise InputError(f"unknown key {key!r}", file=path, line=line(text, key))
    named = data.get("mechanism")
    if named is not None and named != mech.name and \
            (Path(path).parent / str(named)).resolve() != mech.folder:
        raise InputError(f"file is for mechanism {named!r}, not {mech.name!r}", file=path,
                         line=line(text, "mechanism"))
    gravity = data.get("gravity")
    if gravity is not None and (not isinstance(gravity, int | float) or gravity < 0):
        raise InputError("gravity is a magnitude >= 0 m/s^2", file=path,
                         line=line(text, "gravity"))
    t = trajectory_module._time_grid(path, text, data.get("time"))
    motion = data.get("motion")
    if not isinstance(motion, dict):
        raise InputError("missing [motion] table", file=path)
    for key in motion:
        if key not in mech.actuated:
            raise InputError(f"unknown motion key {key!r} (actuated joints: "
                             f"{', '.join(mech.actuated)})", file=path, line=line(text, key))
    levels = np.empty((3, t.size, len(mech.actuated)))
    for j, name in enumerate(mech.actuated):
        if name not in motion:
            raise InputError(f"missing motion expression {name!r}", file=path)
        try:
            parsed = expr.parse(motion[name])
        except expr.ExpressionError as exc:
            raise InputError(f"{name}: {exc}", file=path, line=line(text, name)) from None
        levels[:, :, j] = expr.evaluate_with_derivatives(parsed, t)
    return _frame(mech, t, *levels, path, None if gravity is None else float(gravity),
                  str(data.get("description", "")))


def _csv(path, mech):
    try:
        table = pd.read_csv(path)
    except (ValueError, pd.errors.ParserError) as exc:
        raise InputError(f"malformed CSV: {exc}", file=path) from None
    names = list(mech.actuated)
    need = ["t", *names, *(n + "d" for n in names), *(n + "dd" for n in names)]
    for col in table.columns:
        if col not in need:
            raise InputError(f"unknown column {col!r}", file=path, line=1)
    for col in need:
        if col not in table.columns:
            raise InputError(f"missing column {col!r} (t, the actuated joints and both "
                             "derivative groups are needed)", file=path, line=1)
    try:
        arr = table[need].to_numpy(dtype=float)
    except ValueError as exc:
        raise InputError(f"non-numeric cell: {exc}", file=path) from None
    n = len(names)
    return _frame(mech, arr[:, 0], arr[:, 1:1 + n], arr[:, 1 + n:1 + 2 * n],
                  arr[:, 1 + 2 * n:], path)


def load_motion(path, mech):
    """Read a trajectory of mechanism `mech` (TOML expressions or CSV samples)."""
    loader = trajectory_module.load_trajectory
    if "coordinates" in inspect.signature(loader).parameters:
        return loader(path, mechanism=mech.name, coordinates=tuple(mech.actuated))
    path = Path(path)
    if path.suffix.lower() == ".csv":
        if not path.is_file():
            raise InputError("trajectory file not found", file=path)
        return _csv(path, mech)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError("trajectory file not found", file=path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read: {exc}", file=path) from None
    return _toml(path, text, mech)
