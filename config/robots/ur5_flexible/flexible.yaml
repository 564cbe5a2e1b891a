# The UR5 of example-robot-data (its URDF read from the installed package, not copied here:
# pip install example-robot-data) with a flexible forearm and a long flexible tool extension.
urdf:
  distribution: example-robot-data
  path: cmeel.prefix/share/example-robot-data/robots/ur_description/urdf/ur5_robot.urdf
gravity: [0.0, 0.0, -9.81]
drives: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint, wrist_3_joint]
end_point: {frame: extension, offset: [0.0, 0.0, 1.0]}   # the free end of the extension
payload: {frame: extension, mass: 0.5, com: [0.0, 0.0, 1.0], inertia: [1.0e-4, 1.0e-4, 1.0e-4, 0, 0, 0]}
flexible: {n: 5, variant: nonlinear, coordinates: [phi1, phi2, phi3], damping: 0.002}
flexible_links:
  forearm_link:               # elbow_joint -> wrist_1_joint, 0.392 m along the link's z
    stiffness: {EI: 3.0e+4, GJ: 2.3e+4, rhoA: 5.8, rhoI_p: 0.002}   # rho A L = the UR5's 2.275 kg
  extension:                  # a 1 m carbon tube fixed to the tool flange, along tool0's z
    attach: {parent: tool0, xyz: [0.0, 0.0, 0.0], rpy: [0.0, 0.0, 0.0]}
    length: 1.0
    direction: [0.0, 0.0, 1.0]
    stiffness: {EI: 300.0, GJ: 230.0, rhoA: 0.5, rhoI_p: 1.0e-4}
integrator: {method: hht, step: 0.005, hht_alpha: -0.05}
planning:                     # what the planner knows of this arm, by URDF joint name
  corrected_drives:
    task: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint]
                              # tasks / filter mode: the arm and the two wrist drives that tilt
                              # the extension (wrist_3 turns it about its own axis)
  static_drives: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint]
  tool_axis: [0.0, 0.0, -1.0] # task redundancy: the extension hangs vertically
  ik_seed_deg: {shoulder_lift_joint: -90.0, elbow_joint: 90.0, wrist_1_joint: -90.0,
                wrist_2_joint: -90.0}   # elbow up, the extension straight down
