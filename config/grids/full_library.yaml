# A library of the full preset (docs/planner.md: drives 1-3, n3 = 12, rest-to-rest with a 2 s
# approach, 3D error + 2 s of residual vibration, drive limits 2 rad/s and 3 rad/s^2) over the
# same ranges as paper_library.yaml, for the learned planner's warm start of the optimiser:
#   flexarm batch --grid config/grids/full_library.yaml --out ../library_full
# (~8 s per item on one core). Items whose nominal theta1 breaks the 2 rad/s limit (cycloidal
# peak 2 travel / t_k) are recorded as failed.
description: random motions of the paper arm planned with the full preset
robot: ../robots/paper_arm
n: 5
presets: [full]
sample:
  count: 150
  seed: 14
  # the ranges of config/robots/paper_arm/family.yaml: theta1 travel 30-180 deg, theta2
  # start and end 30-60 deg, t_k 3-8 s, payload 0-25 kg
