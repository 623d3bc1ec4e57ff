"""Names accepted by the API and the command line (no heavy imports: the CLI parser uses them)."""

from __future__ import annotations

MODELS = ("analytic", "pinocchio", "mujoco")
VARIANTS = ("modified", "original")
#: How an engine model computes the papers' table: ``special`` (the engine of the papers'
#: mechanism, the default: the fast path) or ``generic`` (the generic core on the papers'
#: section-9 folder, `mechanism.paper_columns`).
CORES = ("special", "generic")
