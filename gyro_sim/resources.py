"""Where the package's installed files are: scenarios, message definitions."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import List, Optional

from .errors import ParamsError

__all__ = ["share_dir", "config_dir", "scenario_file", "scenario_names", "package_share"]

PACKAGE = "gyro_sim"
_SOURCE_ROOT = Path(__file__).resolve().parent.parent


def package_share(package: str) -> Optional[Path]:
    """``share/<package>`` from the ament index, else below this interpreter's prefix."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        try:
            return Path(get_package_share_directory(package))
        except (PackageNotFoundError, KeyError, LookupError, ValueError, OSError):
            # OSError: AMENT_PREFIX_PATH unset (a plain venv with the PyPI wheels).
            pass
    except ImportError:
        pass
    # ROS 2 wheels from PyPI lay out share/ below the venv prefix without
    # setting AMENT_PREFIX_PATH.
    for prefix in (sys.prefix, *os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)):
        if prefix:
            candidate = Path(prefix) / "share" / package
            if candidate.is_dir():
                return candidate
    return None


def share_dir() -> Optional[Path]:
    return package_share(PACKAGE)


def config_dir() -> Path:
    """Scenario files: the source tree's ``config/`` when run from a checkout, else the install."""
    source = _SOURCE_ROOT / "config"
    if source.is_dir():
        return source
    share = share_dir()
    if share is not None and (share / "config").is_dir():
        return share / "config"
    raise ParamsError("cannot find the scenario directory (config/) of gyro_sim")


def scenario_names() -> List[str]:
    return sorted(p.stem for p in config_dir().glob("*.yaml"))


def scenario_file(name: str) -> Path:
    path = config_dir() / f"{name}.yaml"
    if not path.is_file():
        raise ParamsError(f"unknown scenario {name!r}; known: {', '.join(scenario_names())}")
    return path
