# Seed 002 (Tokar), the long-period gyrocompass off the equator, latitude 15 deg:
# k = 0.3 Gamma w, h = Gamma w.  T = 21 h 38.7 min > T' = 17 h 31.3 min.  The quartic (9)
# gives four equilibria: north (-12.17, 11.75) and south (154.82, -24.27) deg stable,
# saddles (-102.48, 70.58) and (118.53, -58.06) deg.  No closed-form separatrix here:
# the basin comes from integrating the model.  The start (-100, 0) deg - which at the
# equator would lie in the NORTH basin (|alpha| < arccos(-0.3) = 107.5 deg) - settles
# SOUTH at 15 deg (monitor: WARN).  96 samples per sidereal day; converges after ~6.4 days.
/**/gyro_sim:
  ros__parameters:
    model: gyrocompass
    latitude_deg: 15.0
    gamma: 1.0
    k: 2.1876345e-5
    h: 7.292115e-5
    alpha0_deg: -100.0
    beta0_deg: 0.0
    samples_per_revolution: 96
    revolutions: 8
