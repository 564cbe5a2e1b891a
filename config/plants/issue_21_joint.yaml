# The plant of issue 21 with joint elasticity at the column drive: the issue's "joint spring that gives
# a ~4 Hz joint mode". Format: docs/closed_loop.md. SI units.
description: issue 21's plant with a gearbox spring at theta1 (a ~4 Hz joint mode), 0.1 mm / 1e-4 rad noise
flexible_links:
  link3: {EI: 0.85, GJ: 1.0, damping: 3.0}   # factors on the spec's EI, GJ and damping
flexible_joints:                               # the spec's format: a spring-damper motor -> link
  theta1: {stiffness: 7.9e+4, damping: 125.0}  # N m/rad, N m s/rad: 4 Hz, 2 % against the arm's 125 kg m^2 about Z0
payload: {frame: P, mass: 3.37}               # kg at P: 20 % of link 4's 16.85 kg
n: 10                                          # the continuum, finer than the planner's n = 5
noise:                                         # standard deviations (Gaussian, seeded)
  joint_position: 1.0e-4                       # rad, on /joint_states positions
  joint_effort: 0.5                            # N m, on /joint_states efforts (motor current)
  end_point: 1.0e-4                            # m per coordinate, on ~/end_effector_pose
  seed: 22
delay: 0.0                                     # s between a command's receipt and the drives
