"""Models (pure: numpy/scipy/math, no ROS): seed 000's gyroscope and seed 002's gyrocompass."""
