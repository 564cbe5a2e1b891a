# The paper arm's motion family for the trajectory library and the learned planner
# (docs/planner.md, "Trajectory library"): the motion of section 2 (paper_90.yaml) with theta1
# and theta2 moved by the cycloidal law (fig. 4) from their start to their end angle over the
# motion time t_k, from t = 0; the other drives held as in that file (theta3 = 0, the wrist at
# (0, 135, 0) deg). The ranges are the defaults of a sampled grid (config/grids/*.yaml):
# angles in DEGREES (a travel: end = start + travel), t_k in s, payload in kg (a point mass at P).
motion: ../../motions/paper_90.yaml
law: cycloidal
drives:
  theta1: {start: [0.0, 0.0], travel: [30.0, 180.0]}   # gravity is along the column axis:
                                                       # the dynamics do not change with theta1's start
  theta2: {start: [30.0, 60.0], end: [30.0, 60.0]}
duration: [3.0, 8.0]
payload: [0.0, 25.0]
