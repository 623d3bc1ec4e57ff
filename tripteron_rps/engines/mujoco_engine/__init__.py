"""The MuJoCo engine: closed-loop inverse and forward dynamics.

For the two papers' mechanisms:

* `urdf_mjcf`: URDF text -> `mujoco.MjSpec` with exactly the URDF's rigid-body tree;
* `build`: that tree plus the loop closures as MuJoCo equalities, and the MJCF writer;
* `inverse`: ``solve(params, traj, variant)`` -> the output table (docs/columns.md);
* `passes`: the per-sample loops (hot path) of `inverse`;
* `forward`: accelerations under given actuator forces, and the RK4 replay of the checks.

For any section-9 mechanism folder: `generic_build` (the tree with closure sites),
`generic` (the engine, registered by `engines.registry`) and `generic_forward`.
"""

from . import log  # noqa: F401  (installs MuJoCo's one-line warnings before any model is built)
