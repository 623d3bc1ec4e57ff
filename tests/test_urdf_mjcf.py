"""`tripteron_rps.engines.urdf_mjcf`: writing MJCF files that compile to the spec's own model.

Physics at stake: a model file is only a faithful copy of the spec when every number survives
the text round trip. 17 significant digits reproduce a double exactly; the compiled arrays
compared here (masses, CoM, principal inertias and axes, body and joint placements) pass
through at most a re-normalised quaternion and a 3x3 eigen-decomposition, so they agree to
1e-15 relative (a few ulp), while `MjSpec.to_xml`'s 6 digits leave ~1e-7 relative errors.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from test_conformance import ROBOTS, robots_dir

from tripteron_rps.engines.mujoco_engine.urdf_mjcf import mjcf_xml, mjspec_from_urdf

TOL_ROUND_TRIP = 1e-15  # relative to each array's largest entry: a few ulp
FIELDS = (
    "body_mass", "body_pos", "body_quat", "body_ipos", "body_iquat", "body_inertia",
    "jnt_pos", "jnt_axis", "dof_damping", "jnt_limited",
)  # fmt: skip


def _largest_difference(m_a, m_b):
    worst = {}
    for field in FIELDS:
        a, b = getattr(m_a, field).astype(float), getattr(m_b, field).astype(float)
        assert a.shape == b.shape, field
        # a principal axis and its quaternion are defined up to sign: compare q q^T
        if field.endswith("quat"):
            a, b = np.einsum("ni,nj->nij", a, a), np.einsum("ni,nj->nij", b, b)
        worst[field] = np.abs(a - b).max() / max(np.abs(a).max(), 1.0)
    return worst


@pytest.mark.parametrize("robot", sorted(ROBOTS))
def test_mjcf_round_trip_is_exact(robot):
    """The file written by `mjcf_xml` compiles to the spec's model; `to_xml`'s does not."""
    spec = mjspec_from_urdf((robots_dir() / ROBOTS[robot]).read_text())
    model = spec.compile()
    exact = mujoco.MjModel.from_xml_string(mjcf_xml(spec))
    worst = _largest_difference(model, exact)
    assert max(worst.values()) <= TOL_ROUND_TRIP, f"{robot}: {worst}"
    lossy = mujoco.MjModel.from_xml_string(spec.to_xml())  # also: the precision was restored
    assert max(_largest_difference(model, lossy).values()) > 1e-8, robot


def test_bare_tree_survives_the_file():
    """Limits, damping and geoms stay off in the written file (`limited="false"` is written)."""
    spec = mjspec_from_urdf((robots_dir() / ROBOTS["panda"]).read_text())
    m = mujoco.MjModel.from_xml_string(mjcf_xml(spec))
    assert not m.jnt_limited.any() and not m.dof_damping.any() and not m.dof_frictionloss.any()
    assert m.ngeom == 0 and m.neq == 0 and not m.dof_armature.any()
