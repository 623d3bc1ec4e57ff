"""Output files of the command line: written whole or not at all, never over an input.

`write_table` writes a section-5 table as CSV at full precision. The file appears only once
complete (a temporary sibling renamed over it), so an interrupted run leaves the old file or
none, and no temporary file: `sigterm_raises` turns SIGTERM into an exception so that the
clean-up runs (SIGINT already raises KeyboardInterrupt).

* The output is never one of the run's input files (same path after resolving links, or the
  same file by inode: a hard link), which would silently replace the input with the results.
* A symbolic link is written through: its target is replaced and the link stays.
* The new file's mode is 0666 masked by the umask, like any file the user's shell creates
  (`tempfile.mkstemp` would leave 0600).
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import tempfile
from pathlib import Path

from .errors import InputError


class Terminated(BaseException):  # noqa: N818 - the signal's name, like KeyboardInterrupt
    """Raised by the SIGTERM handler of `sigterm_raises`."""


def _raise_terminated(signum, frame):
    raise Terminated(f"terminated by signal {signum}")


@contextlib.contextmanager
def sigterm_raises():
    """Within the block SIGTERM raises `Terminated` (so finally-blocks clean up)."""
    try:
        previous = signal.signal(signal.SIGTERM, _raise_terminated)
    except ValueError:  # not the main thread: leave the handler alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def umask():
    """The process's file-mode creation mask."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def check_not_input(out, inputs):
    """Refuse an output path that is one of the input files (`InputError`)."""
    real = os.path.realpath(out)
    for given in inputs:
        if not given:
            continue
        same = os.path.realpath(given) == real
        with contextlib.suppress(OSError):
            same = same or os.path.samefile(given, out)
        if same:
            raise InputError(f"is the input file {given}: refusing to overwrite it with the "
                             "results (name another --out)", file=str(out))


FULL_PRECISION = 17  # significant digits of %.17g: every float64 reads back bit-identical


def write_table(table, out, *, inputs=(), precision=FULL_PRECISION):
    """Write a table as CSV with `precision` significant digits (default full), no index.

    Args:
        table: pandas.DataFrame (docs/columns.md columns).
        out: output path; a symbolic link is written through (its target is replaced);
            ``"-"`` writes to stdout.
        inputs: the files the run read (trajectory, parameter file): `out` must be none of
            them.
        precision: significant digits (1 to 17).

    Raises:
        InputError: `out` is an input, or a folder.
        OSError: the folder cannot be created or written.
    """
    fmt = f"%.{precision}g"
    if str(out) == "-":
        table.to_csv(sys.stdout, index=False, float_format=fmt, lineterminator="\n")
        sys.stdout.flush()
        return
    check_not_input(out, inputs)
    _atomic(out, lambda f: table.to_csv(f, index=False, float_format=fmt))


def write_text_atomic(out, text):
    """Write a text file whole (the rules of `write_table`: link followed, umask, no leftover)."""
    _atomic(out, lambda f: f.write(text))


def _atomic(out, write):
    """Call ``write(file)`` on a temporary sibling of `out` and rename it over `out`."""
    real = Path(os.path.realpath(out))
    if real.is_dir():
        raise InputError("is a folder; name a file", file=str(out))
    real.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{real.name}.", suffix=".tmp", dir=real.parent)
    try:
        os.fchmod(fd, 0o666 & ~umask())
        with os.fdopen(fd, "w", newline="") as f:
            write(f)
        os.replace(tmp, real)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
