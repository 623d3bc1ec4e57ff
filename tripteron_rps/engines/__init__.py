"""Engine adapters (Pinocchio, MuJoCo) and their shared machinery.

Submodules are imported lazily by `tripteron_rps.solve`, so the analytical models work without
either engine installed:

* `modelgen`: yaml -> xacro -> URDF tree, loop closures, assembled start configurations,
  Pinocchio model; writes `models/generated/`.
* `closed_loop`: the two papers' closure rows and batched solves (their Newton and
  minimum-norm step are `tripteron_rps.closed_loop`'s, the one generic core).
* `registry`: engines for any section-9 mechanism by name (`solve_mechanism`);
  `pinocchio_engine.generic` is the Pinocchio one.
* `pinocchio`, `mujoco`: ``solve(params, traj, variant="modified")`` -> section-5 table.
* `mujoco_engine.urdf_mjcf`, `mjcf`: URDF -> MjSpec and the MJCF writer.
* `state`: the names of an engine's tree coordinates (`solve --state` columns).
"""
