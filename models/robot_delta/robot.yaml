closed_loop: [['closedloop1_A', 'closedloop1_B'], ['closedloop2_B', 'closedloop2_A'], ['closedloop3_A', 'closedloop3_B']]
type: ['6d', '6d', '6d']
name_mot: ['mot1_rod1', 'mot1_rod2']
# this project's keys (docs/mechanisms.md)
description: "Delta robot (two actuated arms here), welds on coaxial revolute pairs: redundant rows; one revolute of each pair locked"
locked_joints: [closedloop1_A, closedloop2_A, closedloop3_A]
initial_configuration:  # assembled (closure residual <= 1e-12), rad
  closedloop3_B: 2.94877809207428
  closedloop2_B: 1.37798176527939
  free2_rod1: 0.176171190450889
  free1_rod1: 0.124280524557546
  mot1_rod1: -0.0730612501185983
  closedloop1_B: 0.481168889953226
  free1_rod2: 0.242666631447289
  mot1_rod2: -0.0710226541570345
  free3_rod3: 1.48064091628593
  free2_rod3: -1.23797428483855
  free1_rod3: -0.0710226541570638
