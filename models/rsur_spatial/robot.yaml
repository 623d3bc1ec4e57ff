# Spatial RSUR four-bar (a mechanism folder, docs/mechanisms.md); see README.md.
name: rsur_spatial
description: "Spatial RSUR four-bar: crank about z, ball (three hinges) to the coupler, universal-joint closure to a rocker about y; skew pivot axes, gravity -z"
urdf: robot.urdf.xacro
# C_A = coupler_tip (its x axis = the coupler's cross axis, normal to the coupler line),
# C_B = rocker_tip (its y axis = the rocker's pivot axis): origins coincide at the
# universal joint's centre B and x_A stays normal to y_B. 4 independent rows, no idle motion.
closed_loop: [[coupler_tip, rocker_tip]]
type: [universal]
name_mot: [crank_pivot]
gravity: [0.0, 0.0, -9.81]          # m/s^2
# Assembled at crank angle 0 (rocker tip below its pivot, coupler cross axis near +z): closed
# form of README.md eq. (S2)-(S4); ball hinges = the intrinsic z-y-x angles of the coupler
# frame relative to the crank. Gap below 1e-14 m (tests/test_own_mechanisms.py).
initial_configuration:
  crank_pivot: 0.0
  ball_z: 0.161531333966473
  ball_y: -0.101625750704479
  ball_x: -0.016530028579400
  rocker_pivot: -0.300087597963377
analytic: rsur_analytic:solve
