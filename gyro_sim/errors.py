"""One exception root for the package; each carries a one-line message for users."""

from pathlib import Path
from typing import Type, Union

__all__ = ["GyroSimError", "ParamsError", "BagError", "ModelError", "RigDataError", "read_text"]


class GyroSimError(Exception):
    """Base of every error gyro_sim raises on purpose."""


class ParamsError(GyroSimError, ValueError):
    """A parameter value or parameter file is not acceptable."""


class ModelError(GyroSimError):
    """The model cannot go on (for example, a solver did not converge)."""


class BagError(GyroSimError):
    """A bag is missing, truncated, corrupt, or cannot be written."""


class RigDataError(GyroSimError, ValueError):
    """A rig's data (a CSV log, another driver's bag) cannot be read as gimbal angles."""


def read_text(path: Union[str, Path], error: Type[GyroSimError], missing: str) -> str:
    """``path``'s UTF-8 text for the files a user names (parameter files, bag metadata).

    A user gets one line, never a traceback: ``error(missing)`` when the file
    does not exist (the caller says what that means and how to fix it),
    ``error("cannot read PATH: reason")`` when it exists but cannot be read.
    """
    try:
        return Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(missing) from None
    except (OSError, UnicodeDecodeError) as exc:
        reason = getattr(exc, "strerror", None) or " ".join(str(exc).split()) or type(exc).__name__
        raise error(f"cannot read {path}: {reason}") from None
