"""Property-based tests of the three readers of a user's input: on arbitrary input the
expression parser, the CSV reader and the parameter loader give a result or an `InputError`
(`ExpressionError` for the parser), never another exception."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tripteron_rps import InputError, load_params, load_trajectory
from tripteron_rps.expr import ExpressionError, evaluate_with_derivatives, parse

ROOT = Path(__file__).resolve().parent.parent
SETTINGS = settings(max_examples=50, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])

# numbers that stress folding: huge, tiny, zero, negative, non-integers
_NUMBER = st.sampled_from(["0", "1", "-1", "2", "64", "0.5", "1e300", "1e-300", "1e99", "9",
                           "1e100", "3.14159", "1e12", "-0.0", "123456789012345678901234567"])
_LEAF = st.one_of(st.just("t"), st.just("pi"), _NUMBER)


def _combine(children):
    return st.one_of(
        st.tuples(children, st.sampled_from(["+", "-", "*", "/", "**"]), children).map(
            lambda a: f"({a[0]}){a[1]}({a[2]})"),
        st.tuples(st.sampled_from(["sin", "cos", "tan", "exp", "log", "sqrt", "abs", "-"]),
                  children).map(lambda a: f"{a[0]}({a[1]})"),
    )


def _check_expression(text):
    t = np.linspace(-1.0, 2.0, 7)
    try:
        levels = evaluate_with_derivatives(parse(text), t)
    except ExpressionError:
        return
    for values in levels:
        assert values.shape == t.shape and values.dtype == float


@SETTINGS
@given(st.recursive(_LEAF, _combine, max_leaves=12))
def test_expressions_give_values_or_expression_error(text):
    """Property: well-formed expressions over extreme numbers and every whitelisted function
    evaluate to float arrays (NaN where not finite) or raise ExpressionError."""
    _check_expression(text)


@SETTINGS
@given(st.text(alphabet=st.characters(codec="utf-8"), max_size=60)
       | st.text(alphabet="t()+-*/.e0123456789 sincotaxplgqrb,[]'=_", max_size=120))
def test_arbitrary_text_gives_values_or_expression_error(text):
    """Property: any text at all parses and evaluates, or raises ExpressionError."""
    _check_expression(text)


_HEADERS = ["t", "X", "Y", "Z", "Xd", "Yd", "Zd", "Xdd", "Ydd", "Zdd", "d1", "d2", "d3", "act_x",
            "W", "", "\ufefft", " t "]
_CELLS = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr),
                   st.integers(-10, 10).map(str), st.sampled_from(["", "nan", "1e-300", "abc",
                                                                   '"1"', "1_0", " 2 "]),
                   st.text(max_size=5))


def _csv_text(draw_header, draw_rows, newline, bom):
    header = ",".join(draw_header)
    rows = [",".join(row) for row in draw_rows]
    return ("\ufeff" if bom else "") + newline.join([header, *rows]) + newline


@SETTINGS
@given(st.lists(st.sampled_from(_HEADERS), min_size=0, max_size=8),
       st.lists(st.lists(_CELLS, min_size=0, max_size=9), max_size=12),
       st.sampled_from(["\n", "\r\n", "\r"]), st.booleans(), st.binary(max_size=4))
def test_csv_reader_gives_trajectory_or_input_error(header, rows, newline, bom, tail):
    """Property: arbitrary CSV text (ragged, non-numeric, BOM, CR/CRLF, trailing bytes that may
    not be UTF-8) is a Trajectory or an InputError naming the file."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "traj.csv"
        path.write_bytes(_csv_text(header, rows, newline, bom).encode() + tail)
        try:
            traj = load_trajectory(path)
        except InputError as exc:
            assert str(exc).startswith(str(path))
            return
        assert np.isfinite(traj.q).all() and np.isfinite(traj.qdd).all()
        assert np.all(np.diff(traj.t) > 0)


_PARAMS = {m: (ROOT / "models" / m / f"{m}.yaml").read_text() for m in ("tripteron", "rps")}
_YAML_VALUES = st.sampled_from([
    "true", "'0.75'", "0.75", "-1", "1.9", ".nan", ".inf", "-.inf", "1.0e+300", "null", "[]",
    "[1, 2]", "[1.0, 0.0, 0.0]", "{}", "9" * 30, "*a", "&a 1", "!!binary aGk=", "0x10", "1e3",
    "[[[[1]]]]", "~", "'\\u00e9'",
])


@SETTINGS
@given(st.sampled_from(sorted(_PARAMS)), st.data())
def test_parameter_loader_gives_params_or_input_error(mechanism, data):
    """Property: the shipped parameter file with one value replaced by any YAML value (or a
    line cut or duplicated) loads or raises an InputError naming the file."""
    lines = _PARAMS[mechanism].splitlines()
    k = data.draw(st.integers(0, len(lines) - 1))
    edit = data.draw(st.sampled_from(["value", "cut", "duplicate"]))
    line = lines[k]
    if edit == "value" and "value: " in line:
        head, _, rest = line.partition("value: ")
        lines[k] = head + "value: " + data.draw(_YAML_VALUES) + ", " + rest.split(", ", 1)[-1]
    elif edit == "cut":
        lines[k] = line[: data.draw(st.integers(0, len(line)))]
    else:
        lines.insert(k, line)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "p.yaml"
        path.write_text("\n".join(lines) + "\n")
        try:
            load_params(path)
        except InputError as exc:
            assert str(exc).startswith(str(path))
