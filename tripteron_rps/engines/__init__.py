"""Engine adapters (Pinocchio, MuJoCo) and their shared machinery.

Submodules are imported lazily by `tripteron_rps.solve`, so the analytical models work without
either engine installed:

* `pinocchio_engine`, `mujoco_engine`: one package per engine, each with its build,
  kinematics, inverse (``inverse.solve(params, traj, variant="modified")`` -> section-5 table)
  and forward modules, and its engine for any mechanism folder (`generic`).
* `modelgen`: yaml -> xacro -> URDF tree, loop closures, assembled start configurations,
  Pinocchio model; writes `models/<mech>/generated/`.
* `closed_loop`: the two papers' closure rows and their Newton (the Newton and minimum-norm
  step are `tripteron_rps.closed_loop`'s, the one generic core); `actuation`: passive rates and
  the [S J_c^T] solve.
* `generic`, `registry`: the engine-independent half of the engines for any section-9
  mechanism, and those engines by name (`solve_mechanism`).
* `rk4`: the RK4 replay shared by both engines' forward simulations.
* `state`: the names of an engine's tree coordinates (`solve --state` columns).
"""
