"""Gate tolerances (`validate/gates.toml`) in named tiers, and the tier of every results row."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

GATES_FILE = Path(__file__).with_name("gates.toml")


@dataclass(frozen=True)
class Tier:
    """A named tolerance: a row passes when rmse <= `rmse` and max_abs <= `max_abs`."""

    name: str
    rmse: float
    max_abs: float
    unit: str

    def passes(self, rmse, max_abs):
        """The verdict for one row's figures."""
        return bool(rmse <= self.rmse and max_abs <= self.max_abs)


def load_tiers(path=GATES_FILE):
    """Tiers by name, from the gates file."""
    data = tomllib.loads(Path(path).read_text())
    return {name: Tier(name, float(v["rmse"]), float(v["max_abs"]), v["unit"])
            for name, v in data["tiers"].items()}


# quantity of a one-model check -> (tier for an exact engine, tier for MuJoCo)
CHECK_TIERS = {
    "energy": ("energy", "energy"),
    "forward_acc": ("forward_exact", "forward_soft"),
    "drift_window": ("drift_exact", "drift_soft"),
}
# The 3-RPS replay has tiers of its own (its larger step and faster instability, gates.toml).
RPS_DRIFT_TIERS = {"drift_window": ("drift_exact_rps", "drift_soft_rps")}


def tier_of(model_a, model_b, quantity, mechanism="tripteron"):
    """Name of the tier gating a row, or None for a row reported without a gate.

    Rows of the over-constrained Tripteron's joint moments are indeterminate (docs/columns.md:
    three self-stress couples) and are not gated.
    """
    if model_b == "-":
        table = RPS_DRIFT_TIERS if mechanism == "rps" and quantity in RPS_DRIFT_TIERS else (
            CHECK_TIERS)
        exact, soft = table[quantity]
        return soft if model_a.startswith("mujoco") else exact
    if quantity.endswith("_moment") and (model_a.endswith("-original")
                                         or model_b.endswith("-original")):
        return None
    return "roundoff"
