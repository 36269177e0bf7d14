"""Cubic interpolation through four neighbouring samples (pure numpy).

The estimators cut revolutions where the spin axis crosses a section and
integrate rho over them; a cubic through four samples puts the crossing
time, the section value and the integral to O(h^4).
"""

from __future__ import annotations

from typing import Any, Sequence, Tuple

import numpy as np

__all__ = ["cubic_integral", "cubic_root", "cubic_value"]



def _cubic(x: np.ndarray, y: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Coefficients of the cubics through rows of 4 points, in ``s = (x - x1) / (x2 - x1)``.

    Scaling to the middle interval keeps the 4x4 systems well conditioned
    whatever the time origin; non-uniform spacing is allowed.
    """
    x = np.atleast_2d(np.asarray(x, dtype=float))
    y = np.atleast_2d(np.asarray(y, dtype=float))
    x0 = x[:, 1]
    h = x[:, 2] - x0
    s = (x - x0[:, None]) / h[:, None]
    vander = s[:, :, None] ** np.arange(4)[None, None, :]
    coef = np.linalg.solve(vander, y[:, :, None])[:, :, 0]
    return coef, x0, h


def cubic_integral(x: Any, y: Any, lo: Any, hi: Any) -> np.ndarray:
    """Integral over ``[lo, hi]`` of the cubic through each row of 4 points ``(x, y)``."""
    coef, x0, h = _cubic(x, y)
    sl = (np.asarray(lo, dtype=float) - x0) / h
    sh = (np.asarray(hi, dtype=float) - x0) / h
    total = np.zeros_like(x0)
    for p in range(4):
        total += coef[:, p] * (sh ** (p + 1) - sl ** (p + 1)) / (p + 1)
    return h * total


def cubic_value(x: Sequence[float], y: Sequence[float], at: float) -> float:
    """The cubic through 4 points, evaluated at ``at``."""
    coef, x0, h = _cubic(x, y)
    s = (at - x0[0]) / h[0]
    return float(((coef[0, 3] * s + coef[0, 2]) * s + coef[0, 1]) * s + coef[0, 0])


def cubic_root(x: Sequence[float], y: Sequence[float]) -> float:
    """The root between ``x[1]`` and ``x[2]`` of the cubic through 4 points (y[1], y[2] bracket it)."""
    coef, x0, h = _cubic(x, y)
    c0, c1, c2, c3 = coef[0]

    def poly(s: float) -> float:
        return ((c3 * s + c2) * s + c1) * s + c0

    if y[2] == 0.0:
        return float(x[2])
    p0, p1 = poly(0.0), poly(1.0)
    if p0 * p1 > 0.0:
        # rounding at a sample sitting on the section: the straight line is as good
        s = y[1] / (y[1] - y[2]) if y[1] != y[2] else 0.5
    else:
        from scipy.optimize import brentq  # here: half a CPU-second of a start

        s = brentq(poly, 0.0, 1.0, xtol=1e-14)
    return float(x0[0] + h[0] * s)
