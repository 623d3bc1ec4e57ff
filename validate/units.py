"""The unit of each quantity group's figures, for the reports (Markdown and LaTeX)."""

from __future__ import annotations

QUANTITY_UNITS = {"energy": "W", "forward_acc": "m/s^2", "drift_window": "m",
                  "pose": "m, -", "act": "N"}
MOMENT_UNIT = "N m"
GENERIC_UNITS = {"act": "N, N m", "lock": "N, N m"}  # prismatic N, revolute N m
BUILTIN_MECHANISMS = ("tripteron", "rps")


def quantity_unit(quantity):
    """Unit of a quantity group of the two papers' mechanisms (``N``, ``N m``, ``W``, ...)."""
    if quantity in QUANTITY_UNITS:
        return QUANTITY_UNITS[quantity]
    return MOMENT_UNIT if quantity.endswith("_moment") else "N"


def unit_of(quantity, mechanism="tripteron"):
    """Unit of a quantity group's figures for a mechanism (a folder's `act` may be N or N m)."""
    if mechanism not in BUILTIN_MECHANISMS and quantity in GENERIC_UNITS:
        return GENERIC_UNITS[quantity]
    return quantity_unit(quantity)
