# Seed 000, Fig. 1: polar base at Moscow, m21 = -m22 = 0.1 -> unstable cycle
# at mu = -0.786 (rho = 141.8 deg); started 2 deg inside it, the axis leaves it.
/**/gyro_sim:
  ros__parameters:
    model: esg
    latitude_deg: 55.8
    base: polar
    m21: 0.1
    m22: -0.1
    rho0_deg: 139.8
