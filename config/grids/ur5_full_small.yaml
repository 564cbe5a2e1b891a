# A small library of the UR5 with its flexible extension for the learned planner on the full
# preset (docs/BENCHMARKS.md): motions drawn from config/robots/ur5_flexible/family.yaml, n = 3:
#   flexarm batch --grid config/grids/ur5_full_small.yaml --out ../library_ur5 --workers 2
description: random motions of the UR5 planned with the full preset at n = 3
robot: ../robots/ur5_flexible
n: 3
presets: [full]
sample:
  count: 160
  seed: 21
