"""Identification of the drift torques from the section returns (pure numpy).

The per-revolution change of mu against the first-order rate f(mu) (seed 000, eqs. 5.1/7.7)
is linear in the torques: :func:`identify_drift_rows` makes one regression row per return,
:class:`LeastSquares` accumulates them, :class:`DriftIdentifier` solves and asks the theory for
the cycles the identified torques predict (:class:`Identification`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from gyro_sim.theory import FirstOrderCycle

__all__ = ["identify_drift_rows", "Identification", "LeastSquares", "DriftIdentifier"]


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


class DriftIdentifier:
    """The torques (m21, m22 on a polar base; and mc1 on an equatorial one) from the returns of one
    chain; ``predictor`` is the estimator's theory (:func:`gyro_monitor.predictions.predict`)."""

    def __init__(self, base: str, predictor: Callable[..., Any]):
        n = {"polar": 2, "equatorial": 3}.get(base)
        self._ls = LeastSquares(n) if n else None
        self._predictor = predictor

    def add(self, mu_a: float, mu_b: float, duration_tau: float, values: Mapping[str, Any]) -> None:
        """One plausible return from ``mu_a`` to ``mu_b`` (``values``: latitude and base)."""
        if self._ls is None:
            return
        row = identify_drift_rows(mu_a, mu_b, duration_tau, values["latitude_deg"], values["base"])
        if row is not None:
            self._ls.add(row, mu_b - mu_a)

    def identify(self, values: Mapping[str, Any]) -> Optional[Identification]:
        """The torques solved from the rows so far and their first-order cycles (None: too few rows)."""
        if self._ls is None:
            return None
        sol = self._ls.solve()
        if sol is None:
            return None
        x, residual = sol
        names = ("m21", "m22", "mc1")[: len(x)]
        trial = dict(values)
        trial.update(dict(zip(names, (float(v) for v in x))))
        try:
            cycles = self._predictor(trial, exact=False).first_order
        except Exception:  # noqa: BLE001 - identified values may be absurd early on
            cycles = ()
        return Identification(names, tuple(float(v) for v in x), residual, self._ls.rows, tuple(cycles))
