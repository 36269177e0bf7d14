# moscow_realistic (epsilon = 0.01: polar base at Moscow, m21 = m22 = 0.01) seen through noisy
# encoders: white noise 1e-4 rad on each angle, angles only (no velocities).  The cycle (38.18 deg)
# is reached ten times slower than in moscow_stable, so the run may take 300 revolutions.
/**/gyro_sim:
  ros__parameters:
    model: esg
    latitude_deg: 55.8
    base: polar
    m21: 0.01
    m22: 0.01
    rho0_deg: 60.0
    noise_sigma_rad: [1.0e-4, 1.0e-4]
    noise_seed: 2
    publish_velocity: false
    revolutions: 300
