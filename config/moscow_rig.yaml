# A test rig's view of moscow_stable (seed 000, Fig. 1: polar base at Moscow, m21 = m22 = 0.1):
# encoders with white noise 2e-5 rad and a quantisation step of 1e-5 rad, a small constant bias
# per angle, and angles only (no velocities).  The truth goes out on /gyro/gimbal_truth.
/**/gyro_sim:
  ros__parameters:
    model: esg
    latitude_deg: 55.8
    base: polar
    m21: 0.1
    m22: 0.1
    rho0_deg: 60.0
    noise_sigma_rad: [2.0e-5, 2.0e-5]
    quantization_rad: 1.0e-5
    bias_rad: [5.0e-5, -3.0e-5]
    noise_seed: 1
    publish_velocity: false
