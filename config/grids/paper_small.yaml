# A small grid of the paper arm's motion family (docs/planner.md, "Trajectory library"):
#   flexarm batch --grid config/grids/paper_small.yaml --out out/library_small
# Angles in DEGREES, durations in s, payload in kg (a point mass at P). Every combination of
# the lists is one item per preset.
description: 3 x 2 x 2 x 2 x 2 motions of the paper arm, the paper's formulation solved by least squares
n: 5                           # sdes of link 3
robot: ../robots/paper_arm
presets: [paper]               # of flexarm_ros.planner.PRESETS: paper | full
overrides: {method: least-squares}   # PlanSettings fields for every preset
grid:
  drives:                      # the varied drives of config/robots/paper_arm/family.yaml
    theta1: {start: [0.0], end: [60.0, 120.0, 170.0]}
    theta2: {start: [40.0, 50.0], end: [45.0, 55.0]}
  duration: [4.0, 6.0]
  payload: [0.0, 15.0]
