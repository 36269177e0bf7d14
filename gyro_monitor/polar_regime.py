"""The polar regime of seed 000's gyroscope (section 8) and the early sign of heading for a pole (pure).

* :func:`fit_spiral`: near the pole, ``z_{n+1} = q z_n + d`` on ``z = alpha1 + i alpha2``
  (seed 000, section 8, eq. 8.2), the focus and its rates (:class:`SpiralFit`);
* :class:`PolarRegime`: on a polar base, the last revolution of gimbal samples, refitted while
  the cone angle is below ``polar_rho_deg``, and whether the axis is in that regime;
* :class:`PoleWatch`: before the first revolution, with no cycle to reach, whether the axis
  is heading for a pole.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any, Deque, Dict, Optional, Sequence, Tuple

import numpy as np

__all__ = ["SpiralFit", "fit_spiral", "PolarRegime", "PoleWatch", "POLAR_FOCUS", "LEFT"]

TWO_PI = 2.0 * math.pi
#: what :meth:`PolarRegime.sample` says of a sample: in the regime, or just left it
POLAR_FOCUS, LEFT = "POLAR_FOCUS", "LEFT"


@dataclass(frozen=True)
class SpiralFit:
    """Seed 000 section 8: the spiral around the focus, fitted to the gimbal samples."""

    alpha1c: float
    alpha2c: float
    lam: float
    nu: float
    multiplier: complex
    samples: int

    def to_json(self) -> Dict[str, Any]:
        return {"alpha1c": self.alpha1c, "alpha2c": self.alpha2c, "lambda": self.lam, "nu": self.nu,
                "samples": self.samples}


def fit_spiral(alpha1: Sequence[float], alpha2: Sequence[float], dtau: float,
               pair_ok: Optional[Sequence[bool]] = None,
               tau: Optional[Sequence[float]] = None) -> Optional[SpiralFit]:
    """Linear least squares of ``z_{n+1} = q z_n + d`` on ``z = alpha1 + i alpha2``.

    The solution (8.2) is ``z - z_c = A exp((-lambda - i nu) tau)``, so the
    centre is ``d / (1 - q)``, ``lambda = -ln|q| / dtau`` and ``nu = -arg(q) / dtau``.
    ``pair_ok[j]`` says whether samples j and j+1 are consecutive (no gap).

    The map needs samples ``dtau`` apart.  ``tau``, the samples' times: where they are
    not on such a grid (a rig's jittered clock), the angles are first interpolated onto
    one (linearly, from the last sample back; a point between two samples a gap apart
    is left out), so that the rates are per unit of tau whatever the sampling.
    """
    if tau is not None and not _on_grid(tau, dtau):
        alpha1, alpha2, pair_ok = _onto_grid(tau, alpha1, alpha2, dtau, pair_ok)
    z = np.asarray(alpha1, dtype=float) + 1j * np.asarray(alpha2, dtype=float)
    if len(z) < 3:
        return None
    zn, zn1 = z[:-1], z[1:]
    if pair_ok is not None:
        ok = np.asarray(pair_ok, dtype=bool)[: len(zn)]
        zn, zn1 = zn[ok], zn1[ok]
    if len(zn) < 3:
        return None
    a = np.column_stack([zn, np.ones_like(zn)])
    (q, d), *_ = np.linalg.lstsq(a, zn1, rcond=None)
    if q == 0 or abs(1.0 - q) < 1e-15:
        return None
    zc = d / (1.0 - q)
    return SpiralFit(float(zc.real), float(zc.imag), float(-math.log(abs(q)) / dtau),
                     float(-np.angle(q) / dtau), complex(q), int(len(zn)))


#: samples this close to a grid of step dtau (relative to dtau) are on it: fitted as they are
GRID_TOLERANCE = 1e-6


def _on_grid(tau: Sequence[float], dtau: float) -> bool:
    """Every step a whole number of ``dtau`` (the simulator's grid, dropped samples being holes in it)."""
    steps = np.diff(np.asarray(tau, dtype=float)) / dtau
    return bool(len(steps) == 0 or np.max(np.abs(steps - np.maximum(np.round(steps), 1.0))) <= GRID_TOLERANCE)


def _onto_grid(tau: Sequence[float], alpha1: Sequence[float], alpha2: Sequence[float], dtau: float,
               pair_ok: Optional[Sequence[bool]]) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The angles interpolated at ``tau[-1] - k dtau`` back to the first sample, oldest first,
    and for each pair of grid points whether every sample interval they span is gap-free."""
    t = np.asarray(tau, dtype=float)
    grid = t[-1] - dtau * np.arange(int(math.floor((t[-1] - t[0]) / dtau)) + 1)[::-1]
    a1 = np.interp(grid, t, np.asarray(alpha1, dtype=float))
    a2 = np.interp(grid, t, np.asarray(alpha2, dtype=float))
    ok_interval = np.ones(len(t) - 1, dtype=bool) if pair_ok is None else np.asarray(pair_ok, dtype=bool)
    # the sample interval each grid point falls in; a grid pair is whole when no interval between is a gap
    where = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 2)
    bad = np.concatenate([[0], np.cumsum(~ok_interval[: len(t) - 1])])
    ok = (bad[where[1:] + 1] - bad[where[:-1]]) == 0
    return a1, a2, ok


class PolarRegime:
    """The spiral near the pole on a polar base (seed 000, section 8).

    ``samples_per_revolution`` samples are kept, alpha1 wrapped; while rho is below the
    ``polar_rho_deg`` limit the spiral is refitted every quarter revolution once half a
    revolution is in.  The regime holds while a spiral is fitted and rho below the limit
    (1.2 times the limit to leave it: hysteresis).
    """

    def __init__(self, samples_per_revolution: int, dtau: float):
        self._n = samples_per_revolution
        self._dtau = dtau
        self._tau: Deque[float] = deque()
        self._a1: Deque[float] = deque()
        self._a2: Deque[float] = deque()
        self._gap: Deque[bool] = deque()
        self._since_fit = 0
        #: the latest fit (None: none, or the regime was left)
        self.spiral: Optional[SpiralFit] = None
        #: the axis is in the polar regime
        self.active = False

    def sample(self, tau: float, a1: float, a2: float, gap: bool, rho: float, limit_deg: float) -> Optional[str]:
        """One gimbal sample at ``tau`` (rad; ``gap``: a hole precedes it): :data:`POLAR_FOCUS`
        while in the regime, :data:`LEFT` on the sample that leaves it, else None."""
        n = self._n
        # alpha1 wrapped: near the pole it is small, whatever turns the ring made before
        self._tau.append(tau)
        self._a1.append(math.remainder(a1, TWO_PI))
        self._a2.append(a2)
        self._gap.append(gap)
        while len(self._a1) > n:
            self._tau.popleft()
            self._a1.popleft()
            self._a2.popleft()
            self._gap.popleft()
        limit = math.radians(limit_deg)
        inside = rho < limit
        self._since_fit += 1
        if inside and len(self._a1) >= n // 2 and (self.spiral is None or self._since_fit >= n // 4):
            ok = [not g for g in list(self._gap)[1:]]
            self.spiral = fit_spiral(self._a1, self._a2, self._dtau, ok, self._tau)
            self._since_fit = 0
        was = self.active
        # hysteresis: leave the regime only clearly outside it
        self.active = self.spiral is not None and (rho < limit if not was else rho < 1.2 * limit)
        if self.active:
            return POLAR_FOCUS
        if was:
            return LEFT
        return None

    def forget_spiral(self) -> None:
        """The regime was left: its fit no longer describes the motion."""
        self.spiral = None


class PoleWatch:
    """Before the first revolution: with no cycle to reach, is the axis heading for a pole?

    On an equatorial base such an axis reaches gimbal lock within a
    revolution or two (Fig. 2, curve 1), so waiting for a full one would
    report nothing before the error.  A quarter revolution of data and a
    clear growth of |mu| (beyond the O(epsilon) ripple within a
    revolution) are enough.
    """

    def __init__(self) -> None:
        self._start: Optional[Tuple[float, float]] = None

    def heading_for_pole(self, tau: float, mu: float) -> bool:
        """One sample's tau and mu = cos(rho): True once the axis clearly heads for a pole."""
        if self._start is None:
            self._start = (tau, mu)
            return False
        tau0, mu0 = self._start
        return tau - tau0 >= 0.5 * math.pi and abs(mu) - abs(mu0) > 0.05
