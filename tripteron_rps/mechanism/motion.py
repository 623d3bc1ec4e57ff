"""Trajectories of a mechanism folder: the actuated joints' motion (``name_mot`` order).

The section-4 formats with the mechanism's coordinate names: TOML ``[motion]`` expressions
keyed by the ``name_mot`` joints, or CSV columns ``t``, the joints and the derivative groups
``<joint>d``, ``<joint>dd``. The one trajectory reader (`tripteron_rps.trajectory`) does the
work; a TOML file's ``mechanism`` must name this mechanism or its folder.
"""

from __future__ import annotations

from ..trajectory import load_trajectory


def load_motion(path, mech, *, refine=1):
    """Read a trajectory of mechanism `mech` (TOML expressions or CSV samples)."""
    return load_trajectory(path, mechanism=mech.name, coordinates=tuple(mech.actuated),
                           folder=mech.folder, refine=refine)
