# A small library of the paper arm for the learned planner on the full preset (docs/BENCHMARKS.md,
# "learned planner, full preset"): motions drawn from the family's ranges
# (config/robots/paper_arm/family.yaml), n = 3, planned with the full preset:
#   flexarm batch --grid config/grids/full_small.yaml --out ../library_full_small --workers 2
description: random motions of the paper arm planned with the full preset at n = 3
robot: ../robots/paper_arm
n: 3
presets: [full]
sample:
  count: 160
  seed: 20
