# Realistic drift (epsilon = 0.01, seed 000 section 3): polar base at Moscow, m21 = m22 = 0.01.
# Same first-order cycle as moscow_stable (38.18 deg), reached ten times slower (multiplier 0.975): from
# 60 deg the mean is within 0.05 deg of the full model's 38.18 deg after about 240 revolutions.
/**/gyro_sim:
  ros__parameters:
    model: esg
    latitude_deg: 55.8
    base: polar
    m21: 0.01
    m22: 0.01
    rho0_deg: 60.0
    revolutions: 300
