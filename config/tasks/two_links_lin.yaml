# two_flexible_links (config/robots/two_flexible_links): a straight line of the tool point P,
# 0.5 m in 2 s; the lift held at 0.25 m (the robot's redundancy rule). SI units, base frame.
# `flexarm plan --robot config/robots/two_flexible_links --task config/tasks/two_links_lin.yaml`
description: two_flexible_links LIN of the tool, 0.5 m in 2 s, lift at 0.25 m, 2 s hold
start:
  position: [1.8, -0.25, 1.2]
motions:
  - type: LIN
    goal: {position: [1.8, 0.25, 1.2]}
    duration: 2.0
    profile: cycloidal
hold: 2.0
cartesian_limits: {max_trans_vel: 1.0, max_trans_acc: 2.0}
drive_limits: {max_velocity: 2.0, max_acceleration: 3.0}
