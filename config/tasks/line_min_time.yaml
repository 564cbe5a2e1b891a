# The LIN of line.yaml as fast as the bounds allow (issue 22): the shortest duration of its
# cycloidal law, stretched from the fastest one within the limits, whose published trajectory
# keeps P within 2 mm of the line and leaves at most 0.1 mm of residual vibration.
# `flexarm plan --task config/tasks/line_min_time.yaml --out out/line_min_time`
description: the shortest LIN of P, 1.5 m, within 2 mm of the line and 0.1 mm residual
start:
  position: [2.6, -0.75, 1.8]       # P, m; inverse kinematics with link 4 hanging vertically
motions:
  - type: LIN
    goal: {position: [2.6, 0.75, 1.8]}
    profile: cycloidal              # no duration: the search stretches the fastest law
hold: 2.0                           # s at rest after the motion (residual vibration window)
cartesian_limits: {max_trans_vel: 1.0, max_trans_acc: 1.5}    # P, m/s and m/s^2 (Pilz)
drive_limits: {max_velocity: 2.0, max_acceleration: 3.0}      # every drive, rad/s and rad/s^2
minimise_time: {residual_bound: 1.0e-4, path_error_bound: 2.0e-3}   # m
