"""Mechanisms of the user's own (docs/mechanisms.md): a tree plus loop closures."""

from .description import (
    ClosureSpec,
    JointSpec,
    Mechanism,
    load_mechanism,
    output_columns,
)

__all__ = ["ClosureSpec", "JointSpec", "Mechanism", "load_mechanism", "output_columns"]
