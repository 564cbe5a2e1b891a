# The benchmark library (docs/BENCHMARKS.md): 500 motions of the paper arm drawn uniformly from
# the ranges of both presets' motions, planned with the paper's formulation (section 3: drive 2,
# n3 = 5, radial objective eq. 8) solved by least squares with exact Jacobians:
#   flexarm batch --grid config/grids/paper_library.yaml --out ../library
# Angles in DEGREES, durations in s, payload in kg at P. theta1 ends at start + travel.
description: 500 random motions of the paper arm for training the learned planner
robot: ../robots/paper_arm
n: 5
presets: [paper]
overrides: {method: least-squares}
sample:
  count: 500
  seed: 13
  # the ranges of config/robots/paper_arm/family.yaml: theta1 travel 30-180 deg, theta2
  # start and end 30-60 deg, t_k 3-8 s, payload 0-25 kg
