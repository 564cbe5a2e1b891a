# Kane, Ryan & Banerjee's spin-up beam (J. Guidance 10(2), 1987): L = 10 m, EI = 1.4e4 N m^2,
# rho A = 1.2 kg/m, no gravity; in-plane bending only (bending about the beam's z, phi3).
urdf: spin_up_beam.urdf
gravity: [0.0, 0.0, 0.0]
end_point: {frame: tip}
flexible:
  n: 10
  variant: nonlinear          # the linear model (eq. 3) misses the centrifugal stiffening
  coordinates: [phi3]
  damping: 0.0
flexible_links:
  beam:                       # from the hub to tip_joint: 10 m along x
    stiffness: {EI: 1.4e+4, rhoA: 1.2}
integrator:
  method: hht
  step: 0.01
  hht_alpha: -0.05
