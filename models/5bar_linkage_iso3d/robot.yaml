closed_loop: [['closedloop3D_1B', 'closedloop3D_1A']]
type: ['3d']
name_mot: ['mot2', 'mot1']
# this project's keys (docs/mechanisms.md)
description: "Planar 5-bar linkage, one point (3d) closure, fully actuated"
initial_configuration:  # assembled (closure residual <= 1e-12), rad
  free1: -0.00048642820340028
  mot1: -0.00231408463641136
  mot2: 0.00210996088997817
  free2: 0.00316182736933879
