"""One BLAS thread around the library's small dense solves (`single_thread`).

The models solve many tiny systems (3x3 to 30x30 per sample, batched): a multithreaded
OpenBLAS call on them costs more in thread wake-ups than it saves, and on a busy machine it is
10-100x slower (the Python API took 2x the time per sample of a process started with
``OPENBLAS_NUM_THREADS=1``). `threadpoolctl` sets the limit of every loaded BLAS (numpy's and
scipy's OpenBLAS, MKL, BLIS) for the duration of a call and restores it afterwards, so the
caller's own numpy work keeps its threads.
"""

from __future__ import annotations

import contextlib
import sys

#: modules whose import loads a BLAS library (numpy's, scipy's own OpenBLAS)
_BLAS_MODULES = ("numpy", "scipy.linalg")
_controllers = {}


def _controller():
    """A `ThreadpoolController` of the BLAS libraries loaded so far (cached: ~4 ms to build)."""
    from threadpoolctl import ThreadpoolController

    key = tuple(name in sys.modules for name in _BLAS_MODULES)
    if key not in _controllers:
        _controllers[key] = ThreadpoolController()
    return _controllers[key]


@contextlib.contextmanager
def single_thread():
    """Context manager: every loaded BLAS runs on one thread inside, as it was after."""
    with _controller().limit(limits=1, user_api="blas"):
        yield
