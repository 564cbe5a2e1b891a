# An excitation motion for `flexarm identify` (docs/closed_loop.md, "Excitation"). Angles in DEGREES.
# Short, quick moves of one drive at a time, each followed by rest: theta1 swings the arm about
# the column (the gearbox spring at theta1 and the link's lateral bending, a ~4 Hz and a ~1 Hz
# mode), theta2 and theta3 pitch it (vertical bending, the payload's gravity and inertia in the
# efforts), and the rests between show each mode's free decay (the damping). Every move is a
# cycloid of at most 2.7 rad/s^2 and 0.47 rad/s (the full preset's limits: 3 rad/s^2, 2 rad/s).
description: identification excitation, theta1 6 deg in 0.5 s, theta2 7 deg in 0.6 s, theta3 -8 deg in 0.6 s, each then at rest
duration: 5.2            # s: the last move ends at 5.2 s
simulated_time: 8.0      # s: 2.8 s of free decay after it
drives:
  theta1: {law: cycloidal, start: 0.0, end: 6.0, t0: 0.0, duration: 0.5}
  theta2: {law: cycloidal, start: 45.0, end: 52.0, t0: 2.2, duration: 0.6}
  theta3: {law: cycloidal, start: 0.0, end: -8.0, t0: 4.6, duration: 0.6}
  theta4x: {law: constant, start: 0.0}
  theta4y: {law: constant, start: 135.0}
  theta4z: {law: constant, start: 0.0}
