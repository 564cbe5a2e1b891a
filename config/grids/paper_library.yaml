# The benchmark library (docs/BENCHMARKS.md): 500 motions of the paper arm drawn uniformly from
# the ranges of both presets' motions, planned with the paper's formulation (section 3: drive 2,
# n3 = 5, radial objective eq. 8) solved by least squares with exact Jacobians:
#   flexarm batch --grid config/grids/paper_library.yaml --out ../library
# Angles in DEGREES, durations in s, payload in kg at P. theta1 ends at start + travel.
description: 500 random motions of the paper arm for training the learned planner
n: 5
presets: [paper]
overrides: {method: least-squares}
sample:
  count: 500
  seed: 13
  theta1_start: [0.0, 0.0]     # the arm is symmetric about the column axis (gravity along it)
  theta1_travel: [30.0, 180.0]
  theta2_start: [30.0, 60.0]
  theta2_end: [30.0, 60.0]
  duration: [3.0, 8.0]
  payload: [0.0, 25.0]
