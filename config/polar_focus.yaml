# Seed 000, section 8: polar base, the axis spirals into a focus near the pole.
# lambda = m21 sin(phi) + m22 (1 - 3 sin^2 phi) = 0.0203 > 0: a stable focus; all six torques move its centre.
gyro_sim:
  ros__parameters:
    model: esg
    latitude_deg: 55.8
    base: polar
    m11: 0.02
    m12: 0.01
    m21: 0.05
    m22: 0.02
    mc1: 0.01
    mc2: -0.01
    rho0_deg: 5.0
