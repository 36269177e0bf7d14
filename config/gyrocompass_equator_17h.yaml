# Seed 002 (Tokar), the long-period gyrocompass at the equator (docs/model.md section 2), the
# case k = 0.5 Gamma w, h = Gamma w.  T about north = 19 h 32.5 min exceeds
# T' = sqrt(2) pi / w = 16 h 55.5 min, so south is stable too: four equilibria,
# north (0, 0) and south (180, 0) stable, saddles (120, -60) and (-120, 60) deg, and
# the separatrices alpha = +-arccos(-k / Gamma w) = +-120 deg.  The start (150, 20) deg
# lies in the south basin (|alpha| > 120 deg): the compass settles SOUTH (monitor: WARN).
# 96 samples per sidereal day (15 min, ~78 per period); converges after ~5.5 days.
/**/gyro_sim:
  ros__parameters:
    model: gyrocompass
    latitude_deg: 0.0
    gamma: 1.0
    k: 3.6460575e-5
    h: 7.292115e-5
    alpha0_deg: 150.0
    beta0_deg: 20.0
    samples_per_revolution: 96
    revolutions: 8
