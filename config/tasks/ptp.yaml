# A point-to-point move (Pilz PTP): all drives synchronised, P goes where the rigid arm takes it.
# From the paper arm's rest pose (link 3 stretched, theta3 = 0: static compensation bends it
# beyond the stretched singularity). The cycloidal law (the paper's fig. 4, zero acceleration at
# both ends): Pilz's trapezoid jumps the drive accelerations, which leaves ~0.2 mm of residual
# vibration the full compensation does not cancel at 2.8 knots/s (docs/planner.md).
description: PTP from the paper's start pose, cycloidal time law within the drive limits
start:
  joints_deg: {theta1: 0.0, theta2: 45.0, theta3: 0.0, theta4y: 135.0}
motions:
  - type: PTP
    goal: {joints_deg: {theta1: 60.0, theta2: 30.0, theta3: 20.0, theta4y: 140.0}}
    profile: cycloidal
    velocity_scaling: 0.5           # of the drive limits (Pilz max_velocity_scaling_factor)
    acceleration_scaling: 0.25
hold: 2.0
drive_limits: {max_velocity: 1.0, max_acceleration: 1.0}
