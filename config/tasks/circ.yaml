# A circular arc of P (Pilz CIRC with an interim point): a half circle of radius 0.5 m in 4 s in a
# horizontal plane. SI units, base frame {0}. `flexarm plan --task config/tasks/circ.yaml`
description: CIRC of P, half circle of radius 0.5 m in 4 s, link 4 vertical, 2 s hold
start:
  position: [2.3, -0.5, 1.8]
motions:
  - type: CIRC
    interim: [2.8, 0.0, 1.8]        # a point on the arc (or center: [x, y, z])
    goal: {position: [2.3, 0.5, 1.8]}
    duration: 4.0
    profile: cycloidal
hold: 2.0
cartesian_limits: {max_trans_vel: 1.0, max_trans_acc: 1.5}
drive_limits: {max_velocity: 2.0, max_acceleration: 3.0}
