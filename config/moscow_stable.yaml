# Seed 000, Fig. 1: polar base at Moscow, m21 = m22 = 0.1 -> stable cycle.
# First order: mu* = 0.786 (rho* = 38.18 deg); full model: mean rho 38.35 deg.
/**/gyro_sim:
  ros__parameters:
    model: esg
    latitude_deg: 55.8
    base: polar
    m21: 0.1
    m22: 0.1
    rho0_deg: 60.0
