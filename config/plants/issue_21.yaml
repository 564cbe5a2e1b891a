# The plant of issue 21: the paper arm as a real one differs from its spec (config/robots/
# paper_arm/flexible.yaml), which the planner keeps using. Format: docs/closed_loop.md. SI units.
description: paper arm, link 3 EI -15 %, damping x3, payload +20 % of link 4 at P, n = 10, sensor noise
flexible_links:
  link3: {EI: 0.85, GJ: 1.0, damping: 3.0}   # factors on the spec's EI, GJ and damping
payload: {frame: P, mass: 3.37}               # kg at P: 20 % of link 4's 16.85 kg
n: 10                                          # the continuum, finer than the planner's n = 5
noise:                                         # standard deviations (Gaussian, seeded)
  joint_position: 1.0e-4                       # rad, on /joint_states positions
  joint_effort: 0.5                            # N m, on /joint_states efforts (motor current)
  end_point: 1.0e-4                            # m per coordinate, on ~/end_effector_pose
  seed: 21
delay: 0.0                                     # s between a command's receipt and the drives
