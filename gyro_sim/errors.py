"""One exception root for the package; each carries a one-line message for users."""

__all__ = ["GyroSimError", "ParamsError", "BagError", "ModelError"]


class GyroSimError(Exception):
    """Base of every error gyro_sim raises on purpose."""


class ParamsError(GyroSimError, ValueError):
    """A parameter value or parameter file is not acceptable."""


class ModelError(GyroSimError):
    """The model cannot go on (for example, a solver did not converge)."""


class BagError(GyroSimError):
    """A bag is missing, truncated, corrupt, or cannot be written."""
