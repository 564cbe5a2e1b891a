# The UR5 example: a half circle of the extension's tip P (radius 0.25 m, horizontal) in 3.5 s
# through an interim point, the extension hanging vertically. SI units, base frame.
# `flexarm plan --robot config/robots/ur5_flexible --task config/tasks/ur5_circ.yaml`
description: UR5 CIRC of the extension's tip, half circle r = 0.25 m in 3.5 s, 2 s hold
start:
  position: [0.45, -0.25, -0.55]
motions:
  - type: CIRC
    interim: [0.70, 0.0, -0.55]
    goal: {position: [0.45, 0.25, -0.55]}
    duration: 3.5
    profile: cycloidal
hold: 2.0
cartesian_limits: {max_trans_vel: 1.0, max_trans_acc: 2.0}
drive_limits: {max_velocity: 2.0, max_acceleration: 3.0}
