# A 3 s move of every drive of the two-flexible-link arm (angles in degrees, the lift in metres).
description: lift 0 -> 0.2 m, yaw 0 -> 60 deg, shoulder 20 -> 40 deg, elbow -30 -> -60 deg in 3 s
duration: 3.0
simulated_time: 4.0
drives:
  lift: {law: cycloidal, start: 0.0, end: 0.2}
  yaw: {law: cycloidal, start: 0.0, end: 60.0}
  shoulder: {law: cycloidal, start: 20.0, end: 40.0}
  elbow: {law: cycloidal, start: -30.0, end: -60.0}
