"""Progress bars for long harness runs (tqdm on stderr; off when stderr is not a terminal)."""

from __future__ import annotations

import sys


def enabled():
    """Whether to draw bars: only on a terminal (logs, pipes and CI stay clean)."""
    return sys.stderr.isatty()


class _Bar:
    """A tqdm bar, or nothing at all when disabled (tqdm is then not even imported)."""

    def __init__(self, total, desc, on):
        self._bar = None
        if on:
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=desc, unit="step", leave=False, file=sys.stderr,
                             dynamic_ncols=True, mininterval=0.0)  # steps are coarse: draw each

    def step(self, label=""):
        """One step done; `label` names what was just finished."""
        if self._bar is not None:
            self._bar.set_postfix_str(label, refresh=False)
            self._bar.update()

    def write(self, line):
        """Print a line to stderr without breaking the bar."""
        if self._bar is not None:
            self._bar.write(line, file=sys.stderr)
        else:
            print(line, file=sys.stderr)

    def close(self):
        """Remove the bar."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def bar(total, desc, on=None):
    """A progress bar of `total` steps (``on=None``: `enabled`)."""
    return _Bar(total, desc, enabled() if on is None else on)
