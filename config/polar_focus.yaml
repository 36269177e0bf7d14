# Seed 000, section 8: polar base, the axis spirals into a focus near the pole.
# lambda = m21 sin(phi) + m22 (1 - 3 sin^2 phi) = 0.0203 > 0: a stable focus; all six torques move its centre
# (m11 != m22, so the erratum in alpha2c shows: the seed's printed form is 0.64 deg off here).
/**/gyro_sim:
  ros__parameters:
    model: esg
    latitude_deg: 55.8
    base: polar
    m11: 0.04
    m12: 0.01
    m21: 0.05
    m22: 0.02
    mc1: 0.01
    mc2: -0.01
    rho0_deg: 5.0
