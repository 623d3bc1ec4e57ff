"""Engine adapters (Pinocchio, MuJoCo) and their shared machinery.

Submodules are imported lazily by `tripteron_rps.solve`, so the analytical models work without
either engine installed:

* `modelgen`: yaml -> xacro -> URDF tree, loop closures, assembled start configurations,
  Pinocchio model; writes `models/generated/`.
* `closed_loop`: engine-independent closure residuals, Jacobians, drift, Newton, least squares.
* `pinocchio`, `mujoco`: ``solve(params, traj, variant="modified")`` -> section-5 table.
* `urdf_mjcf`, `mjcf`: URDF -> MjSpec and the MJCF writer.
* `state`: the names of an engine's tree coordinates (`solve --state` columns).
"""
