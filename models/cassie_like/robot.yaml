closed_loop: [['closedloop1_B', 'closedloop1_A'], ['closedloop2_A', 'closedloop2_B']]
type: ['6d', '6d']
name_mot: ['motor_hip1', 'motor_hip2', 'motor_tigh', 'motor_knee', 'motor_ankle']
# this project's keys (docs/mechanisms.md)
description: "Cassie-like leg: four-bar rods between ball joints (three hinges each) closed by two welds; one spin of each rod locked"
locked_joints: [servo_gauche_half_planta_rode_rev2, tigh_half_hachil_rode_2_rev2]
initial_configuration:  # assembled (closure residual <= 1e-12), rad
  motor_ankle: 0.802868822998971
  free_ankle: -0.931789977934276
  free_knee: 0.972434551574621
  motor_knee: 0.971380011481449
  servo_gauche_half_planta_rode_rev0: -0.986420538587652
  servo_gauche_half_planta_rode_rev1: 1.64550809844225
  foot_2_half_planta_rode_2_rev0: -1.61875308468558
  foot_2_half_planta_rode_2_rev1: 0.53750325607724
  foot_2_half_planta_rode_2_rev2: -0.558523686653906
  tarsus_half_hachil_rode_rev0: 1.73488315599249
  tarsus_half_hachil_rode_rev1: -0.973174231248862
  tarsus_half_hachil_rode_rev2: 0.959436347448405
  tigh_half_hachil_rode_2_rev0: -0.743476082930051
  tigh_half_hachil_rode_2_rev1: -1.44560635366029
