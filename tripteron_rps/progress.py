"""Progress bars (tqdm, on stderr) for the engines' per-sample loops; off unless turned on.

The command line turns them on when stderr is a terminal (`enable`); a bar then appears only
once a loop has run for `DELAY` seconds, so short solves stay quiet. Off, `iterate` returns
its argument unchanged: no cost in the loops.
"""

from __future__ import annotations

import contextlib
import sys

DELAY = 2.0  # [s] a loop shorter than this shows no bar
_state = {"on": False}


def enable(on=True):
    """Turn the bars on or off (the command line: on when stderr is a terminal)."""
    _state["on"] = bool(on)


@contextlib.contextmanager
def bars(on=True):
    """Context manager: bars on (or off) inside, as they were after."""
    before = _state["on"]
    enable(on)
    try:
        yield
    finally:
        enable(before)


def enabled():
    """Whether `iterate` draws bars."""
    return _state["on"]


def iterate(iterable, desc):
    """`iterable`, wrapped in a tqdm bar on stderr when bars are on.

    Args:
        iterable: The samples of one loop (a sized iterable: the bar shows the fraction done).
        desc: What the loop does, e.g. ``"mujoco: closure"``.
    """
    if not _state["on"]:
        return iterable
    from tqdm import tqdm

    return tqdm(iterable, desc=desc, delay=DELAY, leave=False, file=sys.stderr,
                mininterval=0.5, unit="sample", dynamic_ncols=True)
