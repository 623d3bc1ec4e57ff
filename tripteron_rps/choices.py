"""Names accepted by the API and the command line (no heavy imports: the CLI parser uses them)."""

from __future__ import annotations

MODELS = ("analytic", "pinocchio", "mujoco")
VARIANTS = ("modified", "original")
