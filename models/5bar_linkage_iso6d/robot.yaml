closed_loop: [['closedloop6D_1B', 'closedloop6D_1A']]
type: ['6d']
name_mot: ['mot2', 'mot1']
# this project's keys (docs/mechanisms.md)
description: "Planar 5-bar linkage closed by a weld (6d) through a ball joint written as three hinges with massless links"
initial_configuration:  # assembled (closure residual <= 1e-12), rad
  free1: -0.164191614848235
  mot1: 0.13926749888851
  mot2: 0.245181257016168
  free2: -0.10091244355048
  part_4_part_6_rev0: 0.715832747995399
  part_4_part_6_rev2: 1.57079632679489
