# A 1.5 s point-to-point move of the UR5 with its flexible forearm and 1 m tool extension
# (config/robots/ur5_flexible), from that robot's rest pose (its motion.yaml's start). Angles in
# DEGREES. Plan it: flexarm plan --robot config/robots/ur5_flexible --motion THIS --preset full
description: pan 0 -> 30 deg, lift -90 -> -80 deg, elbow 90 -> 80 deg in 1.5 s, wrist held
duration: 1.5
simulated_time: 2.5
drives:
  shoulder_pan_joint: {law: cycloidal, start: 0.0, end: 30.0}
  shoulder_lift_joint: {law: cycloidal, start: -90.0, end: -80.0}
  elbow_joint: {law: cycloidal, start: 90.0, end: 80.0}
  wrist_1_joint: {law: constant, start: 0.0}
  wrist_2_joint: {law: constant, start: -90.0}
  wrist_3_joint: {law: constant, start: 0.0}
