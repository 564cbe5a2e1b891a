# An arm with two flexible links (upper_arm, forearm) and a prismatic lift: arm.urdf.
urdf: arm.urdf
gravity: [0.0, 0.0, -9.81]
end_point: {frame: tool}
payload: {frame: tool, mass: 1.0, com: [0.0, 0.0, 0.05], inertia: [0.001, 0.001, 0.0005, 0, 0, 0]}
material: {density: 2700.0, youngs_modulus: 7.0e+10, poisson_ratio: 0.33}   # aluminium
flexible: {n: 5, variant: nonlinear, coordinates: [phi1, phi2, phi3], damping: 0.002}
flexible_links:
  upper_arm:                  # shoulder -> elbow, 1.2 m along x
    section: {shape: tube, outer: 0.03, inner: 0.027}
  forearm:                    # elbow -> tool_joint (its only child joint), 1.0 m along x
    section: {shape: tube, outer: 0.02, inner: 0.018}
    n: 4
integrator: {method: hht, step: 0.002, hht_alpha: -0.05}
planning:                     # what the planner knows of this arm, by URDF joint name
  corrected_drives:
    task: [yaw, shoulder, elbow]   # tasks / filter mode: the three revolute drives
  posture_deg: {lift: 0.25}   # task redundancy (4 drives, 3-D point): the lift kept at 0.25 m
                              # (metres: a prismatic drive), the arm does the rest
  ik_seed_deg: {lift: 0.25, shoulder: 20.0, elbow: -30.0}   # the elbow branch of motion.yaml
