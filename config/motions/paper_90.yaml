# Section 2 / 3 of the paper: rotation of the column by 90 deg in 5 s. Angles in DEGREES.
description: theta1 0 -> 90 deg, theta2 45 -> 50 deg in 5 s, cycloidal drives (fig. 4)
duration: 5.0            # s, motion time t_k
simulated_time: 5.0      # s, >= duration (longer shows the residual vibration)
drives:
  theta1: {law: cycloidal, start: 0.0, end: 90.0}
  theta2: {law: cycloidal, start: 45.0, end: 50.0}
  theta3: {law: constant, start: 0.0}
  theta4x: {law: constant, start: 0.0}
  theta4y: {law: constant, start: 135.0}
  theta4z: {law: constant, start: 0.0}
