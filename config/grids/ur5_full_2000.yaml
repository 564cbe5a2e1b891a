# The UR5's library of 2000 full-preset motions (issue 20: the learned planner's training set on
# the UR5, as config/grids/full_2000.yaml is the paper arm's): motions drawn from
# config/robots/ur5_flexible/family.yaml, n = 3, planned with the full preset:
#   flexarm batch --grid config/grids/ur5_full_2000.yaml --out ../library_ur5_2000
# Resumable: every finished item is on disk at once; a re-run of the same command skips them.
description: 2000 random motions of the UR5 planned with the full preset at n = 3
robot: ../robots/ur5_flexible
n: 3
presets: [full]
sample:
  count: 2000
  seed: 2021
