"""The one place that cuts a trajectory into chunks of samples and carries the state across.

A model's per-sample arrays (an engine's Jacobians, mass matrices, joint placements, ...)
grow with the trajectory; solved chunk by chunk, a process holds those of one chunk only, so
its memory does not grow with the trajectory's duration. The continuation is carried: a
model solving one chunk returns its *end state* (an engine: the closed tree configuration of
the chunk's last sample), from which the next chunk's first sample is closed by Newton
instead of being assembled afresh, so the Tripteron's elbow branch and the 3-RPS's assembly
branch stay those of the whole trajectory at every chunk border. Each sample is then solved
from a start one sample away (instead of an extrapolation of four), which changes its result
only within the engines' Newton tolerance (round-off; `tests/test_chunks.py`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

#: Samples per chunk [-]: the per-sample engine arrays of one chunk are a few tens of MB
#: (about 6 to 9 kB per sample in the Tripteron's engines), and the Python cost per chunk (an
#: assembly-free Newton start, one batched least squares) is negligible against 2000 samples.
CHUNK_SAMPLES = 2000


def spans(n, size=CHUNK_SAMPLES):
    """The chunks of `n` samples: (first, stop) index pairs covering 0..n-1 in order.

    Every chunk has `size` samples but the last (at least one sample; n = 0 gives one empty
    chunk, so that a model still sees, and refuses, an empty trajectory).
    """
    if size < 1:
        raise ValueError(f"chunk size {size} < 1")
    return [(i, min(i + size, n)) for i in range(0, n, size)] or [(0, 0)]


def piece(traj, first, stop):
    """Samples first..stop-1 of a trajectory, as a trajectory (views of its arrays)."""
    return dataclasses.replace(traj, t=traj.t[first:stop], q=traj.q[first:stop],
                               qd=traj.qd[first:stop], qdd=traj.qdd[first:stop])


def run(traj, solve_piece, size=CHUNK_SAMPLES, extra=None):
    """Solve a trajectory chunk by chunk, carrying the state: yields (slice, output) in order.

    Args:
        traj: the whole trajectory.
        solve_piece: ``solve_piece(chunk, start, *extra_rows) -> (output, end)``: `start` is
            None for the first chunk, else the previous chunk's `end` (a model without state
            returns None).
        size: samples per chunk.
        extra: arrays over the samples (first axis N) passed to `solve_piece` sliced to the
            chunk (e.g. the actuator forces of a forward-dynamics check), or None.
    """
    start = None
    for first, stop in spans(len(traj), size):
        rows = slice(first, stop)
        out, start = solve_piece(piece(traj, first, stop), start,
                                 *(np.asarray(x)[rows] for x in (extra or ())))
        yield rows, out

