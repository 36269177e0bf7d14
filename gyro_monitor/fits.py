"""Data-only fits of the monitor (pure numpy): drift torques, the polar spiral.

* :func:`identify_drift_rows` / :class:`LeastSquares`: the per-revolution change of mu
  against the first-order rate f(mu) (seed 000, eqs. 5.1/7.7), linear in the torques;
* :func:`fit_spiral`: near the pole, ``z_{n+1} = q z_n + d`` on ``z = alpha1 + i alpha2``
  (seed 000, section 8, eq. 8.2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from gyro_sim.theory import FirstOrderCycle

__all__ = ["identify_drift_rows", "Identification", "LeastSquares", "SpiralFit", "fit_spiral"]

TWO_PI = 2.0 * math.pi


def _drift_basis(mu: float, latitude_deg: float, base: str) -> Optional[List[float]]:
    """Columns of the first-order rate f(mu), linear in the torques (seed 000 eqs. 5.1, 7.7).

    polar: ``(1 - mu^2) [m21 sin phi + m22 (1 - 3 sin^2 phi) mu]``;
    equatorial: the same plus ``mc1 sqrt(1 - mu^2)``.  None for other bases
    (no closed form to identify against).
    """
    s = math.sin(math.radians(latitude_deg))
    w = 1.0 - mu * mu
    cols = [w * s, w * (1.0 - 3.0 * s * s) * mu]
    if base == "polar":
        return cols
    if base == "equatorial":
        return cols + [math.sqrt(max(0.0, w))]
    return None


def identify_drift_rows(mu_a: float, mu_b: float, duration_tau: float, latitude_deg: float,
                        base: str) -> Optional[List[float]]:
    """One regression row for ``delta mu = integral of f over the revolution``.

    The integral is the trapezoid in the two section values times the
    revolution's duration; the row multiplies (m21, m22[, mc1]).
    """
    fa = _drift_basis(mu_a, latitude_deg, base)
    fb = _drift_basis(mu_b, latitude_deg, base)
    if fa is None or fb is None:
        return None
    return [0.5 * duration_tau * (a + b) for a, b in zip(fa, fb)]


@dataclass(frozen=True)
class Identification:
    """Torques identified from the section returns, and the cycle they predict."""

    names: Tuple[str, ...]
    values: Tuple[float, ...]
    #: RMS of delta mu not explained by the fit
    residual: float
    returns: int
    cycles: Tuple[FirstOrderCycle, ...] = ()

    def to_json(self) -> Dict[str, Any]:
        return {"torques": dict(zip(self.names, self.values)), "residual": self.residual, "returns": self.returns,
                "cycles": [{"mu": c.mu, "rho_deg": c.rho_deg, "stable": c.stable} for c in self.cycles]}


class LeastSquares:
    """Normal equations accumulated one row at a time: O(1) memory for an endless run."""

    def __init__(self, n: int):
        self.ata = np.zeros((n, n))
        self.atb = np.zeros(n)
        self.btb = 0.0
        self.rows = 0

    def add(self, row: Sequence[float], b: float) -> None:
        a = np.asarray(row, dtype=float)
        self.ata += np.outer(a, a)
        self.atb += a * b
        self.btb += b * b
        self.rows += 1

    def solve(self) -> Optional[Tuple[np.ndarray, float]]:
        n = len(self.atb)
        if self.rows <= n:
            return None
        try:
            x = np.linalg.solve(self.ata, self.atb)
        except np.linalg.LinAlgError:
            return None
        sse = max(0.0, self.btb - 2.0 * x @ self.atb + x @ self.ata @ x)
        return x, math.sqrt(sse / self.rows)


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
               pair_ok: Optional[Sequence[bool]] = None) -> Optional[SpiralFit]:
    """Linear least squares of ``z_{n+1} = q z_n + d`` on ``z = alpha1 + i alpha2``.

    The solution (8.2) is ``z - z_c = A exp((-lambda - i nu) tau)``, so the
    centre is ``d / (1 - q)``, ``lambda = -ln|q| / dtau`` and ``nu = -arg(q) / dtau``.
    ``pair_ok[j]`` says whether samples j and j+1 are consecutive (no gap).
    """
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
