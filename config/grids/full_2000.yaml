# The paper arm's library of 2000 full-preset motions (issue 23), the training set of the learned
# planner: motions drawn from the family's ranges (config/robots/paper_arm/family.yaml: theta1
# travel 30-180 deg, theta2 start/end 30-60 deg, t_k 3-8 s, payload 0-25 kg at P), n = 3, planned
# with the full preset (docs/BENCHMARKS.md, "A library of 2000 motions"):
#   flexarm batch --grid config/grids/full_2000.yaml --out ../library_full_2000
# Resumable: every finished item is on disk at once; a re-run of the same command skips them.
description: 2000 random motions of the paper arm planned with the full preset at n = 3
robot: ../robots/paper_arm
n: 3
presets: [full]
sample:
  count: 2000
  seed: 2000
