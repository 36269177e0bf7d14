# What rig 7 knows of its gyroscope (an instrument file: the simulator's params file format).
# m21 is a nominal value from the last calibration; the torques not named are unknown.
gyro_sim:
  ros__parameters:
    model: esg
    latitude_deg: 55.8
    base: polar
    m21: 0.1
