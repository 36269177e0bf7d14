"""What every rig-data reader returns: the gimbal angles of a rig, sample by sample."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

__all__ = ["RigSeries"]


@dataclass(frozen=True)
class RigSeries:
    """Gimbal angles read from a rig's data, on the model's branch.

    The arrays have one entry per sample that has both angles, in increasing
    time; a sample with an angle missing is left out and counted in
    ``samples_skipped``.
    """

    #: sample stamps, ns, on the source's own clock (epoch time for ISO or epoch-second logs and bags)
    stamps_ns: np.ndarray
    #: outer ring angle, rad, continuous (unwrapped) on the model's branch
    alpha1: np.ndarray
    #: inner ring angle, rad, within [-pi/2, pi/2] (the model's branch)
    alpha2: np.ndarray
    #: samples the source has but that carry no angle (an empty or NaN cell, a joint missing from a message)
    samples_skipped: int
    #: what was read, for messages and reports (``PATH (columns ...)``, ``DIR topic /x joints a, b``)
    source: str
    #: the 1-based file line of each sample (CSV), or None where the source has no lines
    lines: Optional[np.ndarray] = None

    def __post_init__(self) -> None:
        n = len(self.stamps_ns)
        if len(self.alpha1) != n or len(self.alpha2) != n or (self.lines is not None and len(self.lines) != n):
            raise ValueError("RigSeries: stamps, angles and lines differ in length")

    def __len__(self) -> int:
        return len(self.stamps_ns)

    @property
    def t_s(self) -> np.ndarray:
        """The stamps in seconds from the first sample, float64 (relative, so no epoch-sized rounding)."""
        if not len(self.stamps_ns):
            return np.zeros(0)
        return (self.stamps_ns - self.stamps_ns[0]).astype(np.float64) * 1e-9
