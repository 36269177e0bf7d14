"""gyro_sim: gyroscopes on the rotating Earth, simulated and checked against theory."""

__version__ = "0.1.0"
