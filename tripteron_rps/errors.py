"""One base exception for the library's errors; the CLI turns each into `error: ...` and exit 2."""

from __future__ import annotations


class TripteronRpsError(Exception):
    """An error about the user's input, located as precisely as known.

    `str()` gives ``FILE[:LINE][: t=T s][: limb L]: MESSAGE`` (docs/architecture.md section 4),
    leaving out the parts that are unknown.

    Args:
        message: What is wrong, in words a researcher understands.
        file: The file the error is about.
        line: 1-based line of the file (the CSV header is line 1).
        t: Time of the first bad sample [s].
        limb: Limb (``x``, ``y``, ``z``) or leg (``1``, ``2``, ``3``) concerned.
    """

    def __init__(self, message, *, file=None, line=None, t=None, limb=None):
        super().__init__(message)
        self.message = message
        self.file = None if file is None else str(file)
        self.line = line
        self.t = t
        self.limb = limb

    def located(self, *, file=None, line=None):
        """Return the same error with the file (and line) filled in where still unknown."""
        return type(self)(
            self.message,
            file=self.file if self.file is not None else file,
            line=self.line if self.line is not None else line,
            t=self.t,
            limb=self.limb,
        )

    def __str__(self):
        parts = []
        if self.file is not None:
            parts.append(self.file if self.line is None else f"{self.file}:{self.line}")
        if self.t is not None:
            parts.append(f"t={self.t:.6g} s")
        if self.limb is not None:
            parts.append(f"limb {self.limb}")
        parts.append(self.message)
        return ": ".join(parts)


class InputError(TripteronRpsError):
    """A file that is missing, malformed or inconsistent (trajectory, parameters)."""


class WorkspaceError(TripteronRpsError):
    """A pose outside the workspace or at a singularity; `t`, `limb`: the first bad sample."""


class InputWarning(UserWarning):
    """Something about an input file worth knowing that is not an error.

    The message starts with the file: ``FILE: MESSAGE``.
    """


# numpy's floating-point warnings carry no information here: every result a user sees is
# checked for finiteness and reported with its file and sample time.
_SILENCED = r"(overflow|underflow|invalid value|divide by zero) encountered"


def install_warning_lines(context=None, stream=None):
    """Show every warning as one ``warning: FILE: MESSAGE`` line (no source line, no traceback).

    Call once at the start of a command (the CLI, ``python -m validate`` and its workers).
    numpy's floating-point RuntimeWarnings are silenced (see `_SILENCED`).

    Args:
        context: the file named when a warning's message does not start with one (e.g. the
            trajectory being run); None: the message alone.
        stream: where the lines go; None: `sys.stderr` at the time of the warning.
    """
    import sys
    import warnings

    def show(message, category, filename, lineno, file=None, line=None):
        text = " ".join(str(message).split())
        if context is not None and not text.startswith(f"{context}:"):
            text = f"{context}: {text}"
        print(f"warning: {text}", file=stream or sys.stderr)

    warnings.showwarning = show
    warnings.filterwarnings("ignore", message=_SILENCED, category=RuntimeWarning)


def one_line(exc):
    """``Type: message`` of an unexpected exception, on one line."""
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def shown(value, n=40):
    """`repr(value)`, cut to `n` characters, for messages about a user's value."""
    text = repr(value)
    return text if len(text) <= n else text[:n] + "..."
