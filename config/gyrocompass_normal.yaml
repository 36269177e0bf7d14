# Seed 002 (Tokar), an ordinary gyrocompass at Moscow (55.8 deg): undamped period about
# north T = 84.4 min (Schuler-like), far below T' = sqrt(2) pi / w' = 30 h 6.6 min, so
# k >> Gamma w' and the south equilibrium is a saddle.  Damping h gives a damping ratio
# of 0.5.  Started 10 deg from south at (170, 0) deg, the compass swings away from south
# and settles NORTH at (-2.786, 0.092) deg (the damping deviation and elevation of (4)).
# 1000 samples per sidereal day (86 s, ~59 per period); converges after ~3.2 days.
/**/gyro_sim:
  ros__parameters:
    model: gyrocompass
    latitude_deg: 55.8
    gamma: 1.0
    period_north_s: 5064.0
    h: 1.2407e-3
    alpha0_deg: 170.0
    beta0_deg: 0.0
    samples_per_revolution: 1000
    revolutions: 4
