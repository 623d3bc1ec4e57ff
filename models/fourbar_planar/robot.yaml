# Planar crank-rocker four-bar (a mechanism folder, docs/mechanisms.md); see README.md.
name: fourbar_planar
description: "Planar crank-rocker four-bar in the x-y plane, actuated crank, one revolute closure at the coupler-rocker pin, gravity -y in the plane"
urdf: robot.urdf.xacro
# C_A = the coupler's tip frame, C_B = the rocker's tip frame: origins at the pin B, z axes
# along the pin axis (world z). With the planar tree the closure's fz, mx, my rows are
# redundant (identically satisfied): forces and moments in the plane are unique.
closed_loop: [[coupler_tip, rocker_tip]]
type: [revolute]
name_mot: [crank_pivot]
gravity: [0.0, -9.81, 0.0]          # m/s^2, in the plane of the mechanism
# Assembled at crank angle 0 (the open branch, pin B at +y): closed form of README.md
# eq. (2)-(3); the pin gap at these values is below 1e-14 m (tests/test_own_mechanisms.py).
initial_configuration: {crank_pivot: 0.0, crank_pin: 0.775193373310361, rocker_pivot: 1.369438406004566}
analytic: fourbar_analytic:solve
