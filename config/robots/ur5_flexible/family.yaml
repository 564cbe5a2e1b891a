# The UR5's motion family for the trajectory library and the learned planner (docs/planner.md,
# "Trajectory library"): motion.yaml with the pan, lift and elbow moved by the cycloidal law from
# their start to their end angle over the motion time t_k, from t = 0; the wrist held as there.
# The ranges are the defaults of a sampled grid: angles in DEGREES (a travel: end = start +
# travel), t_k in s, payload in kg (a point mass at P, the extension's free end, on top of the
# 0.5 kg the spec's own payload puts there: that is part of the arm).
motion: motion.yaml
law: cycloidal
drives:
  shoulder_pan_joint: {start: [0.0, 0.0], travel: [30.0, 120.0]}   # about gravity: its start
                                                                     # does not change the dynamics
  shoulder_lift_joint: {start: [-100.0, -70.0], end: [-100.0, -60.0]}
  elbow_joint: {start: [60.0, 100.0], end: [50.0, 100.0]}
duration: [2.5, 5.0]
payload: [0.0, 1.0]
