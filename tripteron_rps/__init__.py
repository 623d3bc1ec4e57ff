"""tripteron-rps: analytical dynamics of the Tripteron and the 3-RPS, checked against engines.

The Python API (README.md, "Use")::

    import tripteron_rps as tr
    params = tr.load_params("tripteron")
    traj = tr.load_trajectory("validate/trajectories/tripteron_paper_eq71.toml")
    table = tr.solve(params, traj, model="analytic", variant="modified")

The names below are imported on first use (PEP 562), so that ``import tripteron_rps.cli``
does not load numpy, pandas or sympy: the command line starts fast.
"""

from __future__ import annotations

import importlib

#: public name -> the submodule defining it
_EXPORTS = {
    "MODELS": "api", "VARIANTS": "api", "solve": "api", "solve_array": "api",
    "COLUMNS": "columns", "RPS_COLUMNS": "columns", "TRIPTERON_COLUMNS": "columns",
    "column_groups": "columns",
    "InputError": "errors", "TripteronRpsError": "errors", "WorkspaceError": "errors",
    "RpsParams": "params", "TripteronParams": "params", "load_params": "params",
    "Trajectory": "trajectory", "load_trajectory": "trajectory",
}

__all__ = sorted(_EXPORTS)
__version__ = "0.1.0"


def __getattr__(name):
    """Import the submodule that defines `name` on first access."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__():
    """The public names, imported or not."""
    return sorted({*globals(), *_EXPORTS})
