# A 3 s point-to-point move of the UR5 with its flexible tool extension (angles in degrees).
description: pan 0 -> 90 deg, lift -90 -> -60 deg, elbow 90 -> 60 deg in 3 s, wrist held
duration: 3.0
simulated_time: 5.0
drives:
  shoulder_pan_joint: {law: cycloidal, start: 0.0, end: 90.0}
  shoulder_lift_joint: {law: cycloidal, start: -90.0, end: -60.0}
  elbow_joint: {law: cycloidal, start: 90.0, end: 60.0}
  wrist_1_joint: {law: constant, start: 0.0}
  wrist_2_joint: {law: constant, start: -90.0}
  wrist_3_joint: {law: constant, start: 0.0}
