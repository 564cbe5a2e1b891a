# The spin-up of Kane, Ryan & Banerjee: Omega(t) = (Omega_s / T_s)(t - (T_s / 2 pi) sin(2 pi t / T_s))
# up to Omega_s = 6 rad/s (343.7747 deg/s) at T_s = 15 s, then constant. Angles in degrees.
description: hub spin-up to 6 rad/s in 15 s, then constant speed
duration: 15.0
simulated_time: 20.0
drives:
  hub: {law: spin_up, start: 0.0, speed: 343.77467707849394}
