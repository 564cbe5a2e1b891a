# The manipulator of Adamiec-Wojcik (2010), section 2 (fig. 1): which link of paper_arm.urdf is
# flexible, its beam data and discretisation, and the integrator. SI units: m, kg, Pa, s.
# Format and conventions: docs/model.md ("Robots: a URDF and a flexible-link spec").
urdf: paper_arm.urdf
motion: ../../motions/paper_90.yaml   # the motion it runs unless told otherwise (section 2)
gravity: [0.0, 0.0, -9.81]    # m/s^2, the vector g in the base frame (Z0 up)
drives: [theta1, theta2, theta3, theta4x, theta4y, theta4z]   # order of theta in outputs
end_point: {frame: P}         # the end of link 4
flexible:                     # defaults of every flexible link
  n: 5                        # spring-damping elements (n + 1 rfes); 0 = rigid link
  variant: nonlinear          # nonlinear (eq. 2) | linear (eq. 3), for the whole model
  coordinates: [phi1, phi2, phi3]   # torsion, bending about y, bending about z (fig. 3)
  damping: 0.003              # s, stiffness-proportional: d = damping * c (zeta_1 ~ 0.9 %)
flexible_links:
  link3:                      # runs from theta3 to theta4z: 2.5 m along its x axis
    section: {shape: box, outer: 0.06, inner: 0.0598}   # square sides a_e, a_i
    material:
      density: 7801.0         # kg/m^3 (paper)
      youngs_modulus: 2.1e+11 # Pa (paper)
      poisson_ratio: 0.3      # steel (not in the paper); G = E / (2 (1 + nu)) = 80.8 GPa
planning:                     # what the planner knows of this arm, by URDF joint name
  corrected_drives:           # the drives each formulation corrects (unlisted: the first three)
    paper: [theta2]           # section 3: theta2 only
    task: [theta1, theta2, theta3, theta4y]   # tasks in space / filter mode: the arm and the
                              # wrist theta4y, which puts link 4 back upright against the slope
                              # of the sagging link 3
  static_drives: [theta1, theta2, theta3, theta4y, theta4z]   # the drives that move P
                              # (theta4x turns link 4 about its own axis)
  tool_axis: [0.0, 0.0, -1.0] # task redundancy: link 4 hangs vertically (as in the paper's pose
                              # theta4y = 135 deg at theta2 + theta3 = 45 deg)
  ik_seed_deg: {theta2: 60.0, theta3: -30.0, theta4y: 120.0}   # elbow up, link 4 vertical
integrator:
  method: hht                 # newmark (beta_N 1/4, gamma_N 1/2) | hht (HHT-alpha)
  step: 0.005                 # s
  hht_alpha: -0.05            # HHT-alpha in [-1/3, 0]
  tolerance: 1.0e-8           # rad, Newton correction of the flexible coordinates
  max_iterations: 30
