# The UR5 example (config/robots/ur5_flexible): a straight line of the extension's tip P, 0.5 m
# in 2 s, the extension hanging vertically (the robot's redundancy rule). SI units, base frame.
# `flexarm plan --robot config/robots/ur5_flexible --task config/tasks/ur5_lin.yaml`
description: UR5 LIN of the extension's tip, 0.5 m in 2 s, extension vertical, 2 s hold
start:
  position: [0.45, -0.25, -0.55]
motions:
  - type: LIN
    goal: {position: [0.45, 0.25, -0.55]}
    duration: 2.0
    profile: cycloidal
hold: 2.0
cartesian_limits: {max_trans_vel: 1.0, max_trans_acc: 2.0}
drive_limits: {max_velocity: 2.0, max_acceleration: 3.0}
