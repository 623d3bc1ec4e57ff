"""`make bench`'s mechanism-folder section: one row per folder with a trajectory, each with its
tree's dof and both generic engines' us/sample (no timing asserts: the figures are noisy and go
to reports/bench.md, not into a gate)."""

from __future__ import annotations

import math

from tripteron_rps.engines.pinocchio_engine.generic import PinocchioMechanism
from tripteron_rps.mechanism import load_mechanism
from tripteron_rps.trajectory import peek_mechanism
from validate import bench
from validate.generic import is_generic

N = 5  # samples per solve: enough to time a call, small enough for a fast test


def _rows(lines):
    """Table rows of the section: mechanism -> list of its cells."""
    rows = [[c.strip() for c in line.strip().strip("|").split("|")] for line in lines
            if line.startswith("| ") and not line.startswith(("| mechanism", "| ---"))]
    return {cells[0]: cells for cells in rows}


def test_generic_section_has_one_row_per_mechanism_folder_with_a_trajectory():
    # the folders the catalogue trajectories name (by catalogue name or path, like the harness;
    # the bare names tripteron and rps are the papers' special engines: the section above)
    mechs = {}
    for p in sorted((bench.ROOT / "validate" / "trajectories").glob("*.toml")):
        if is_generic(p):
            mech = load_mechanism(peek_mechanism(p), relative_to=p.parent)
            mechs.setdefault(mech.name, mech)
    expected = set(mechs)
    assert {"cassie_like", "robot_delta", "fourbar_planar", "rps_folder"} <= expected

    lines = bench.generic_section(N, repeats=1)
    assert lines[0] == bench.GENERIC_HEADING
    rows = _rows(lines)
    assert set(rows) == expected
    for name, (_, dof, closures, samples, pin_us, mj_us, floor, mark) in rows.items():
        mech = mechs[name]
        # every tree joint is a 1-dof joint: the dof is Pinocchio's nv
        assert int(dof) == PinocchioMechanism(mech).model.nv == len(mech.joints), name
        assert int(closures) == len(mech.closures) >= 1, name
        assert int(samples) == N, name
        for figure in (pin_us, mj_us):
            assert math.isfinite(float(figure)) and float(figure) > 0, (name, figure)
        if name in bench.GENERIC_FLOORS:
            assert float(floor) == bench.GENERIC_FLOORS[name], name
            worst = max(float(pin_us), float(mj_us))
            assert mark == ("ok" if worst <= float(floor) else "MISS"), name
        else:
            assert floor == mark == "", name
