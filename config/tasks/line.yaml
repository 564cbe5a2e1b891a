# A straight line of P (Pilz LIN): 1.5 m across the arm's plane in 3 s. SI units, base frame {0};
# angles in degrees only in *_deg keys. `flexarm plan --task config/tasks/line.yaml --out out/line`
description: LIN of P, 1.5 m in 3 s, link 4 vertical, cycloidal time law, 2 s hold
start:
  position: [2.6, -0.75, 1.8]       # P, m; inverse kinematics with link 4 hanging vertically
motions:
  - type: LIN
    goal: {position: [2.6, 0.75, 1.8]}
    duration: 3.0                   # s (without it: the fastest law within the limits)
    profile: cycloidal              # cycloidal (zero acceleration at the ends) | trapezoidal (Pilz)
hold: 2.0                           # s at rest after the motion (residual vibration window)
cartesian_limits: {max_trans_vel: 1.0, max_trans_acc: 1.5}    # P, m/s and m/s^2 (Pilz)
drive_limits: {max_velocity: 2.0, max_acceleration: 3.0}      # every drive, rad/s and rad/s^2
