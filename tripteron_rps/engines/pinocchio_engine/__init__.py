"""The Pinocchio engine (package `pin`): closed-loop inverse and forward dynamics.

For the two papers' mechanisms (the generated URDF trees plus `modelgen`'s loop closures):

* `build`: the model, data and closure frames of one parameter set, built once and cached;
* `kinematics`: closed configurations and rates of a trajectory (Newton on the closures);
* `inverse`: ``solve(params, traj, variant)`` -> the output table (docs/columns.md);
* `forward`: accelerations under given actuator forces, and the RK4 replay of the checks.

For any section-9 mechanism folder: `generic` (`PinocchioMechanism`, registered by
`engines.registry`).
"""
