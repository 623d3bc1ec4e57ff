# Spatial RSSR four-bar with the coupler's spin locked (a mechanism folder, docs/mechanisms.md);
# see README.md.
name: rssr_spatial
description: "Spatial RSSR four-bar: crank about z, balls (three hinges; point closure) at both coupler ends, rocker about y; the coupler's idle spin held by locking ball_x; gravity -z"
urdf: robot.urdf.xacro
# C_A = coupler_tip, C_B = rocker_tip: origins coincide at the ball centre B.
closed_loop: [[coupler_tip, rocker_tip]]
type: [3d]
name_mot: [crank_pivot]
# Without the lock the coupler spins freely about its line A-B (an idle direction); ball_x is
# the hinge about that line, held at its initial_configuration value (0.3 rad).
locked_joints: [ball_x]
gravity: [0.0, 0.0, -9.81]          # m/s^2
# Assembled at crank angle 0 (rocker tip below its pivot): closed form of README.md; ball_z,
# ball_y are the z-y angles of the coupler line relative to the crank, ball_x the lock angle.
# Gap below 1e-14 m (tests/test_own_mechanisms.py).
initial_configuration:
  crank_pivot: 0.0
  ball_z: 0.161531333966473
  ball_y: -0.101625750704479
  ball_x: 0.3
  rocker_pivot: -0.300087597963377
analytic: rssr_analytic:solve
