# Polar base at Moscow, m21 = m22 = 0.1 and a body torque mc2 = -0.03 (seed 000 eq. 7.2; docs/model.md).
# First order: the body torque drops out (38.18 deg); the full model's cycle is at 33.15 deg.
/**/gyro_sim:
  ros__parameters:
    model: esg
    latitude_deg: 55.8
    base: polar
    m21: 0.1
    m22: 0.1
    mc2: -0.03
    rho0_deg: 60.0
