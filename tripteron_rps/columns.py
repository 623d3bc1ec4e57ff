"""Output column names of every model (docs/columns.md; an interface: keep them exactly)."""

from __future__ import annotations

_COMPONENTS = ("fx", "fy", "fz", "mx", "my", "mz")


def _wrenches(joints, members):
    return [f"{j}_{m}_{c}" for j in joints for m in members for c in _COMPONENTS]


TRIPTERON_JOINTS = ("pu", "ul", "le")
TRIPTERON_LIMBS = ("x", "y", "z")
TRIPTERON_INPUTS = ("X", "Y", "Z")
TRIPTERON_COLUMNS = (
    ["t", *TRIPTERON_INPUTS, "act_x", "act_y", "act_z"]
    + _wrenches(TRIPTERON_JOINTS, TRIPTERON_LIMBS)
)

RPS_JOINTS = ("rl", "pu", "sp")
RPS_LEGS = ("1", "2", "3")
RPS_INPUTS = ("d1", "d2", "d3")
RPS_POSE = ("px", "py", "pz", "e0", "e1", "e2", "e3")
RPS_COLUMNS = (
    ["t", *RPS_INPUTS, *RPS_POSE, "act_1", "act_2", "act_3"] + _wrenches(RPS_JOINTS, RPS_LEGS)
)

COLUMNS = {"tripteron": TRIPTERON_COLUMNS, "rps": RPS_COLUMNS}
INPUTS = {"tripteron": TRIPTERON_INPUTS, "rps": RPS_INPUTS}


def column_groups(mechanism):
    """Quantity groups compared by the harness (docs/architecture.md section 4), in report order.

    Args:
        mechanism: ``"tripteron"`` or ``"rps"``.

    Returns:
        dict mapping a quantity name (``act``, ``<joint>_force``, ``<joint>_moment``, and
        ``pose`` for the 3-RPS) to its list of column names.
    """
    if mechanism == "tripteron":
        joints, members, prefix = TRIPTERON_JOINTS, TRIPTERON_LIMBS, ["act_x", "act_y", "act_z"]
    elif mechanism == "rps":
        joints, members, prefix = RPS_JOINTS, RPS_LEGS, ["act_1", "act_2", "act_3"]
    else:
        raise ValueError(f"unknown mechanism {mechanism!r}")
    groups = {"act": prefix}
    for j in joints:
        groups[f"{j}_force"] = [f"{j}_{m}_{c}" for m in members for c in ("fx", "fy", "fz")]
        groups[f"{j}_moment"] = [f"{j}_{m}_{c}" for m in members for c in ("mx", "my", "mz")]
    if mechanism == "rps":
        groups["pose"] = list(RPS_POSE)
    return groups


#: prefixes of the columns `solve --state` adds (the engine's tree state, `engines.state`)
STATE_PREFIXES = ("q_", "qd_", "qdd_")


def is_output_column(mechanism, name):
    """True for a column of `solve`'s output that is not a trajectory input.

    The section-5 columns other than ``t`` and the inputs, and the ``--state`` columns: a
    trajectory reader given a `solve` output ignores these (with one warning).
    """
    if name == "t" or name in INPUTS[mechanism]:
        return False
    return name in COLUMNS[mechanism] or name.startswith(STATE_PREFIXES)
