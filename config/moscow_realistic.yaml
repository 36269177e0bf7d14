# Realistic drift (epsilon = 0.01, seed 000 section 3): polar base at Moscow, m21 = m22 = 0.01.
# Same first-order cycle as moscow_stable (38.18 deg), reached ten times slower; full model 38.18 deg.
gyro_sim:
  ros__parameters:
    model: esg
    latitude_deg: 55.8
    base: polar
    m21: 0.01
    m22: 0.01
    rho0_deg: 60.0
