"""Hostile and unusual input files through `tripteron-rps solve`: each ends as exactly one
`error: FILE...` line and exit status 2 (or succeeds where the input is legal), and returns at
all, i.e. within bounded time and memory (the reader refuses before it allocates)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tripteron_rps import InputError, load_trajectory
from tripteron_rps.trajectory import MAX_SAMPLES, peek_mechanism

ROOT = Path(__file__).resolve().parent.parent
PARAMS = (ROOT / "models" / "tripteron" / "tripteron.yaml").read_text()
HEAD = 'mechanism = "tripteron"\n[time]\nstart = 0.0\nstop = 0.5\nstep = 0.01\n[motion]\n'
# 9 levels of 9 aliases: 9**9 (387 million) nodes once expanded, from 400 bytes
BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{c}: &{c} [{', '.join([f'*{p}'] * 9)}]\n" for p, c in zip("abcdefgh", "bcdefghi",
                                                                 strict=True))
GOOD_CSV = "t,X,Y,Z\n" + "".join(f"{k * 0.01},0.7,0.4,0.2\n" for k in range(10))


def _write(path, content):
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_bytes(content.encode())
    return path


def _toml(d, x="0.7", head=HEAD, name="traj.toml"):
    return _write(d / name, f'{head}X = "{x}"\nY = "0.4"\nZ = "0.2"\n')


def _grid(d, start, stop, step, pre=""):
    return _write(d / "grid.toml", f'{pre}mechanism = "tripteron"\n[time]\nstart = {start}\n'
                  f'stop = {stop}\nstep = {step}\n[motion]\nX = "0.7"\nY = "0.4"\nZ = "0.2"\n')


def _params(d, old, new):
    assert old in PARAMS
    return _write(d / "p.yaml", PARAMS.replace(old, new, 1))


def _solve(run_cli, d, traj, *extra):
    return run_cli("solve", "tripteron", traj, "--out", d / "out.csv", *extra)


def _assert_one_error(status, err, name):
    """Exit 2 and exactly one `error:` line, naming the file; warnings may precede it."""
    errors = [line for line in err.splitlines() if line.startswith("error: ")]
    assert status == 2, err
    assert len(errors) == 1 and name in errors[0], err
    assert "Traceback" not in err


# class 2: inputs that used to end in a traceback
@pytest.mark.parametrize(("make", "what"), [
    (lambda d: _toml(d, "sqrt(-1)"), "t=0 s: X: value is not finite or not real"),
    (lambda d: _toml(d, "(-1)**0.5"), "t=0 s: X: value is not finite or not real"),
    (lambda d: _toml(d, "1/0"), "t=0 s: X: '1 / 0' is not finite"),
    (lambda d: _toml(d, "tan(pi/2)"), "t=0 s: X: 'tan(pi / 2)' is not finite"),
    (lambda d: _toml(d, "log(0)"), "t=0 s: X: 'log(0)' is not finite"),
    (lambda d: _toml(d, "0.7 + log(t - 0.2)"), "t=0 s: X: value is not finite"),
    (lambda d: _toml(d, "exp(2000*t)"), "t=0.35 s: X: second derivative is not finite"),
    (lambda d: _toml(d, "sin(1e300*1e300)"), "larger than 1e+100"),
    (lambda d: _toml(d, "-" * 1990 + "1"), "too long"),
    (lambda d: _toml(d, "sin(" * 150 + "t" + ")" * 150), "nested more than"),
    (lambda d: _toml(d, "0.7 + abs(sqrt(t))"), "cannot differentiate it exactly"),
    (lambda d: _toml(d, head=HEAD.replace('"tripteron"', '["tripteron"]')),
     "mechanism must be a name or a folder path"),
    (lambda d: _grid(d, -1.7e308, 1.7e308, 1.0), "more than the limit"),
    (lambda d: _grid(d, 0, "9" * 400, 1), "time.stop must be a finite number"),
    (lambda d: _grid(d, 0, "9" * 5000, 1), "malformed TOML"),
    (lambda d: _write(d / "deep.toml", "a = " + "[" * 3000 + "]" * 3000), "nested too deeply"),
    (lambda d: _write(d / "f.csv", "t,X,Y,Z\n0," + "1" * 200_000 + ",0.4,0.2\n"),
     "f.csv:2: malformed CSV: field larger than field limit"),
    (lambda d: _write(d / "q.csv", 't,X,Y,Z\n0,"0.7,0.4,0.2\n'), "q.csv"),
])
def test_class2_one_error_line_not_a_traceback(run_cli, tmp_path, make, what):
    path = make(tmp_path)
    status, _, err = _solve(run_cli, tmp_path, path)
    _assert_one_error(status, err, path.name)
    assert what in err


def test_class2_non_utf8_parameter_file(run_cli, tmp_path):
    params = _write(tmp_path / "p.yaml", PARAMS.encode() + b"# caf\xe9\n")
    status, _, err = _solve(run_cli, tmp_path, _toml(tmp_path), "--params", params)
    _assert_one_error(status, err, "p.yaml")
    line = PARAMS.count("\n") + 1
    assert f"p.yaml:{line}: not UTF-8 text: invalid byte 0xe9 at byte offset " \
           f"{len(PARAMS.encode()) + 5}" in err


# class 3: inputs that used to run for ever or allocate gigabytes
@pytest.mark.parametrize(("make", "what"), [
    (lambda d: _toml(d, "0*((((((2**64)**64)**64)**64)**64)**64)"), "8192 bits"),
    (lambda d: _toml(d, "0*((((2+t-t)**64)**64)**64)"), "8192 bits"),
    (lambda d: _toml(d, "9**9**9"), "8192 bits"),
    (lambda d: _toml(d, "0.7 + 0.01*" + "sin(" * 30 + "t" + ")" * 30), "too complex"),
    (lambda d: _toml(d, "*".join(f"sin({k}*t)" for k in range(1, 60))), "too complex"),
    (lambda d: _toml(d, "/".join(f"(t+{k})" for k in range(1, 50))), "too complex"),
    (lambda d: _grid(d, 0, 9.999998, 1e-6), f"9999999 samples: more than the limit of "
     f"{MAX_SAMPLES}"),
    (lambda d: _write(d / "big.toml", HEAD + "#" * (2 << 20)), "more than the limit of"),
    (lambda d: _write(d / "line.csv", "t,X,Y,Z\n" + "0," * 600_000), "line.csv:2: line longer"),
])
def test_class3_refused_up_front(run_cli, tmp_path, make, what):
    path = make(tmp_path)
    status, _, err = _solve(run_cli, tmp_path, path)
    _assert_one_error(status, err, path.name)
    assert what in err


def test_class3_csv_rows_beyond_the_sample_limit(run_cli, tmp_path, monkeypatch):
    """The row limit stops reading at the first row over it (a smaller limit, same code)."""
    monkeypatch.setattr("tripteron_rps.trajectory_csv.MAX_SAMPLES", 50)
    rows = "".join(f"{k},0.7,0.4,0.2,0,0,0,0,0,0\n" for k in range(10_000))
    path = _write(tmp_path / "rows.csv", "t,X,Y,Z,Xd,Yd,Zd,Xdd,Ydd,Zdd\n" + rows)
    status, _, err = _solve(run_cli, tmp_path, path)
    _assert_one_error(status, err, "rows.csv:52: more than the limit of 50 samples")


@pytest.mark.parametrize(("make", "what"), [
    (lambda d: Path("/dev/zero"), "/dev/zero: is a character device, not a regular file"),
    (lambda d: d, "is a directory, not a regular file"),
    (lambda d: (os.mkfifo(d / "fifo.yaml"), d / "fifo.yaml")[1], "is a FIFO (named pipe)"),
    (lambda d: d / "missing.yaml", "missing.yaml: no such file"),
    (lambda d: _write(d / "p.yaml", PARAMS + BOMB), "aliases (*a) are not allowed"),
    (lambda d: _write(d / "p.yaml", "a: " + "[" * 2000 + "]" * 2000), "nested more than"),
])
def test_class3_parameter_files_that_never_end(run_cli, tmp_path, make, what):
    params = make(tmp_path)
    status, _, err = _solve(run_cli, tmp_path, _toml(tmp_path), "--params", params)
    _assert_one_error(status, err, str(params))
    assert what in err


def test_class3_trajectory_that_is_not_a_file(run_cli, tmp_path):
    os.mkfifo(tmp_path / "fifo.csv")
    inside_a_file = _toml(tmp_path) / "x.toml"
    for path, what in [(tmp_path / "fifo.csv", "FIFO"), (Path("/dev/null"), "character device"),
                       (tmp_path, "directory"), (inside_a_file, "no such file")]:
        status, _, err = _solve(run_cli, tmp_path, path)
        _assert_one_error(status, err, str(path))
        assert what in err


def test_class3_memory_stays_bounded_under_an_address_space_limit(tmp_path):
    """The bombs run in one child process limited to 1.5 GB of address space: each still
    exits 2 (a MemoryError would be a sign of unbounded allocation)."""
    resource = pytest.importorskip("resource")
    bomb = _write(tmp_path / "p.yaml", BOMB)
    cases = [[str(_toml(tmp_path, "0*((((((2**64)**64)**64)**64)**64)**64)", name="a.toml"))],
             [str(_grid(tmp_path, 0, 9.999998, 1e-6))],
             [str(_toml(tmp_path, name="b.toml")), "--params", str(bomb)],
             [str(_toml(tmp_path, name="c.toml")), "--params", "/dev/zero"]]
    script = ("import sys, json\nfrom tripteron_rps.cli import main\n"
              f"print(json.dumps([main(['solve', 'tripteron', *c, '--out', {str(tmp_path)!r} + "
              f"'/o.csv']) for c in {cases!r}]))\n")

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (1536 << 20, 1536 << 20))

    env = dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1")
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env,
                          preexec_fn=limit, timeout=300)
    assert proc.stdout.strip() == "[2, 2, 2, 2]", proc.stderr
    assert proc.stderr.count("error: ") == 4 and "MemoryError" not in proc.stderr


# class 7: wrong or leaking messages
def test_class7_bom_crlf_accepted(run_cli, tmp_path):
    csv = _write(tmp_path / "bom.csv", ("\ufeff" + GOOD_CSV).replace("\n", "\r\n"))
    toml = _write(tmp_path / "bom.toml", ("\ufeff" + HEAD + 'X = "0.7"\nY = "0.4"\nZ = "0.2"\n')
                  .replace("\n", "\r\n"))
    params = _write(tmp_path / "bom.yaml", ("\ufeff" + PARAMS).replace("\n", "\r\n"))
    for traj in (csv, toml):
        status, _, err = _solve(run_cli, tmp_path, traj, "--params", params)
        assert status == 0, err
    assert "error" not in err


@pytest.mark.parametrize(("old", "new", "what"), [
    ("mass: {value: 2.0", "mass: {value: true", "'upper_link.mass' must be a finite number, got "
     "True"),
    ("mass: {value: 2.0", 'mass: {value: "0.75"', "must be a finite number, got '0.75'"),
    ("mass: {value: 2.0", "mass: {value: .nan", "must be a finite number, got nan"),
    ("axis: {value: [1.0, 0.0, 0.0]", 'axis: {value: ["1.0", 0.0, 0.0]', "got '1.0'"),
    ("axis: {value: [1.0, 0.0, 0.0]", "axis: {value: [1.0, 0.0]", "list of 3 numbers"),
    ("elbow_sign: {value: 1,", "elbow_sign: {value: 1.9,", "must be one of 1, -1, got 1.9"),
    ("gravity: {value: 9.81", "gravity: {value: 1.0e+300", "gravity must be a magnitude in "
     "[0, 1000] m/s^2"),
    ("mechanism: tripteron", "mechanism: [tripteron]", "must set mechanism"),
])
def test_class7_parameter_values_must_be_numbers(run_cli, tmp_path, old, new, what):
    params = _params(tmp_path, old, new)
    status, _, err = _solve(run_cli, tmp_path, _toml(tmp_path), "--params", params)
    _assert_one_error(status, err, "p.yaml")
    assert what in err


@pytest.mark.parametrize(("pre", "what"), [
    ("gravity = 1e300\n", "gravity is a magnitude in m/s^2 and must lie in [0, 1000]"),
    ("gravity = inf\n", "gravity must be a finite number, got inf"),
    ('gravity = "9.81"\n', "gravity must be a finite number, got '9.81'"),
])
def test_class7_toml_gravity_is_bounded(run_cli, tmp_path, pre, what):
    status, _, err = _solve(run_cli, tmp_path, _grid(tmp_path, 0, 1, 0.1, pre=pre))
    _assert_one_error(status, err, "grid.toml:1")
    assert what in err


def test_class7_tiny_csv_spacing_is_blamed_on_its_line(run_cli, tmp_path):
    rows = "".join(f"{k * 1e-300},{0.7 + 1e-3 * k},0.4,0.2\n" for k in range(10))
    path = _write(tmp_path / "tiny.csv", "t,X,Y,Z\n" + rows)
    status, _, err = _solve(run_cli, tmp_path, path)
    _assert_one_error(status, err, "tiny.csv:3: samples closer than 1e-09 s")


def test_class7_solve_output_reads_back_with_one_warning(run_cli, tmp_path):
    """Columns of a model's output are ignored (one warning); any other column is an error."""
    out = tmp_path / "first.csv"
    status, _, err = run_cli("solve", "tripteron", _toml(tmp_path), "--out", out)
    assert status == 0, err
    status, _, err = run_cli("solve", "tripteron", out, "--out", tmp_path / "second.csv")
    warnings = [line for line in err.splitlines() if "ignoring" in line]
    assert status == 0 and len(warnings) == 1, err
    assert warnings[0].startswith(f"warning: {out}: ignoring 57 output column(s) (act_x, ")
    unknown = _write(tmp_path / "u.csv", GOOD_CSV.replace("t,X,Y,Z", "t,X,Y,Z,W").replace(
        "\n", ",1\n").replace("W,1", "W"))
    status, _, err = _solve(run_cli, tmp_path, unknown)
    _assert_one_error(status, err, "u.csv:1: unknown column 'W'")


def test_class7_library_warnings_are_single_lines(run_cli, tmp_path):
    path = _write(tmp_path / "s.csv", GOOD_CSV)
    status, _, err = _solve(run_cli, tmp_path, path)
    assert status == 0
    assert err.splitlines() == [f"warning: {path}: first derivatives and second derivatives not "
                                "given; computed from a quintic spline fitted to the positions"]


# section 9: coordinates given by the caller
def test_generic_coordinates_toml_and_csv(tmp_path):
    toml = _write(tmp_path / "five.toml", 'mechanism = "../models/five_bar"\n[time]\nstart = 0\n'
                  'stop = 1\nstep = 0.5\n[motion]\nmot1 = "0.2*t"\nmot2 = "-t**2"\n')
    assert peek_mechanism(toml) == "../models/five_bar"
    assert peek_mechanism(tmp_path / "x.csv") is None
    traj = load_trajectory(toml, "five_bar", coordinates=("mot1", "mot2"))
    assert traj.names == ("mot1", "mot2") and traj.mechanism == "five_bar"
    assert traj.q.tolist() == [[0, 0], [0.1, -0.25], [0.2, -1]]
    assert traj.qdd[:, 1].tolist() == [-2, -2, -2]
    rows = ("t,mot1,mot2,mot1d,mot2d,mot1dd,mot2dd,act_mot1,j3_fx,loop1_mz,lock_rod\n"
            "0,1,2,3,4,5,6,7,8,9,10\n")
    with pytest.warns(UserWarning, match="ignoring 4 output column"):
        traj = load_trajectory(_write(tmp_path / "g.csv", rows), "five_bar",
                               coordinates=["mot1", "mot2"])
    assert traj.qd.tolist() == [[3, 4]]
    with pytest.raises(InputError, match="unknown motion key 'X'"):
        load_trajectory(_toml(tmp_path), "five_bar", coordinates=["mot1", "mot2"])
    with pytest.raises(InputError, match="partial derivative group: missing mot2dd"):
        load_trajectory(_write(tmp_path / "p.csv", "t,mot1,mot2,mot1dd\n0,1,2,3\n"),
                        coordinates=["mot1", "mot2"])
    folder = tmp_path.parent / "models" / "five_bar"
    assert load_trajectory(toml, "five_bar", coordinates=["mot1", "mot2"], folder=folder).t.size
    assert load_trajectory(toml, "5bar", coordinates=["mot1", "mot2"], folder=folder).t.size
    with pytest.raises(InputError, match="five.toml:1: file is for mechanism '../models/five_bar'"):
        load_trajectory(toml, "5bar", coordinates=["mot1", "mot2"], folder=tmp_path)
    with pytest.raises(InputError, match="clash"):
        load_trajectory(toml, coordinates=["a", "ad"])


def test_streamed_reader_locates_bad_bytes_across_chunks(tmp_path, monkeypatch):
    """With 7-byte chunks, characters split between chunks decode, and a bad byte is named by
    its offset from the start of the file and its line."""
    from tripteron_rps import files

    monkeypatch.setattr(files, "_CHUNK", 7)
    good = _write(tmp_path / "u.csv", "\ufefft,\u00e9X\r\nline2 \u20ac\u20ac\n")
    assert list(files.iter_lines(good)) == ["t,\u00e9X\r\n", "line2 \u20ac\u20ac\n"]
    data = b"abc\nd\xc3\xa9f\nghijklmnop\nqr\xffs\n"
    with pytest.raises(InputError, match="v.csv:4: .* 0xff at byte offset 22"):
        list(files.iter_lines(_write(tmp_path / "v.csv", data)))
    with pytest.raises(InputError, match="w.csv:2: .* 0xc3 at byte offset 5"):
        list(files.iter_lines(_write(tmp_path / "w.csv", b"abc\nd\xc3")))


def test_yaml_numbers_in_exponent_form_are_numbers(tmp_path):
    """A plain ``2e0`` is the number 2 (YAML 1.2; PyYAML alone reads it as text), a quoted one
    stays a string and is refused."""
    from tripteron_rps import load_params

    plain = load_params(_params(tmp_path, "mass: {value: 2.0", "mass: {value: 2e0"))
    assert plain.upper.mass == 2.0
    with pytest.raises(InputError, match="got '2e0'"):
        load_params(_params(tmp_path, "mass: {value: 2.0", 'mass: {value: "2e0"'))


def test_from_arrays_with_coordinate_names():
    from tripteron_rps import Trajectory

    traj = Trajectory.from_arrays("five_bar", [0.0, 0.1], [[1, 2], [3, 4]], [[0, 0]] * 2,
                                  [[0, 0]] * 2, names=("mot1", "mot2"))
    assert traj.q.shape == (2, 2) and traj.names == ("mot1", "mot2")
    with pytest.raises(InputError, match="unknown mechanism"):
        Trajectory.from_arrays(["x"], [0.0], [[1, 2, 3]], [[0, 0, 0]], [[0, 0, 0]])
