# Seed 000, Fig. 2 curve 4: equatorial base, m21 = -m22 = -mc1 = 0.1:
# unstable cycle at mu = 0.180, stable at mu = 0.801 (first order 36.79 deg; full model 36.39 deg).
/**/gyro_sim:
  ros__parameters:
    model: esg
    latitude_deg: 55.8
    base: equatorial
    m21: 0.1
    m22: -0.1
    mc1: -0.1
    rho0_deg: 60.0
