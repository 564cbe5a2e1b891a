# 60 more motions of the paper arm at short motion times (t_k 3-4.5 s: where the residual
# vibration makes the learned planner's map steepest, docs/BENCHMARKS.md), into the same library
# as full_small.yaml (the same robot, n, family and preset):
#   flexarm batch --grid config/grids/full_small_short.yaml --out ../library_full_small --workers 2
description: 60 short motions of the paper arm planned with the full preset at n = 3
robot: ../robots/paper_arm
n: 3
presets: [full]
sample:
  count: 60
  seed: 22
  duration: [3.0, 4.5]
