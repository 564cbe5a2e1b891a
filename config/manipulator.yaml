# The manipulator of Adamiec-Wojcik (2010), section 2 (fig. 1). SI units: m, kg, Pa, s.
# Every key is optional (missing keys take these values); unknown keys are rejected.
gravity: [0.0, 0.0, -9.81]   # m/s^2, the vector g in {0} (Z0 up)
material:                     # default for every link; a link may override with its own `material:`
  density: 7801.0             # kg/m^3 (paper)
  youngs_modulus: 2.1e+11     # Pa (paper)
  poisson_ratio: 0.3          # steel (not in the paper); G = E / (2 (1 + nu)) = 80.8 GPa
links:
  column:                     # link 1, rotary column, theta1 about Z0
    length: 0.58
    section: {shape: tube, outer: 0.04, inner: 0.03}   # radii r_e, r_i
    mass: 14.8                # kg, as given (the tube alone would weigh 9.95 kg)
  link2:                      # theta2 raises it
    length: 1.0
    section: {shape: box, outer: 0.06, inner: 0.0598}  # square sides a_e, a_i
  link3:                      # the flexible link (discretised below)
    length: 2.5
    section: {shape: box, outer: 0.06, inner: 0.0598}
  link4:                      # wrist link, end point P at its tip
    length: 0.6
    section: {shape: box, outer: 0.1, inner: 0.08}
flexible_link:
  n: 5                        # spring-damping elements (n + 1 rfes); 0 = rigid link 3
  variant: nonlinear          # nonlinear (eq. 2) | linear (eq. 3)
  coordinates: [phi1, phi2, phi3]   # torsion, bending about y, bending about z (fig. 3)
  damping: 0.003              # s, stiffness-proportional: d = damping * c (zeta_1 ~ 0.9 %)
integrator:
  method: hht                 # newmark (beta 1/4, gamma 1/2) | hht (HHT-alpha)
  step: 0.005                 # s
  hht_alpha: -0.05            # HHT-alpha in [-1/3, 0]
  tolerance: 1.0e-8           # rad, Newton correction of the flexible coordinates
  max_iterations: 30
