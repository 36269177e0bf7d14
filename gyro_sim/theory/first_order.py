"""Seed 000's first-order averaging: the slow rate f(mu) and its zeros.

Along the generating solution (3.1), ``mu = const, sigma = -tau``, the slow
variable ``mu = cos(rho)`` obeys ``mu' = <m_3xi>_tau = f(mu)`` (3.2).  Since
``u . (u x k) = 0``, ``m_3xi = u . m = u . w`` with ``w = dk/dtau`` the full
right-hand side, so the average can be taken of the simulator's own ``w``.

* Polar base (scheme 1), and any base without body torques: (5.1),
  ``f = (1 - mu^2) [m21 sin(phi) + m22 (1 - 3 sin^2 phi) mu]``; the body
  torques average out on a polar base (section 7).
* Equatorial base (scheme 2): (7.7), the same plus ``mc1 sqrt(1 - mu^2)``.
* Any other base with body torques: the average of ``u . w`` over sigma,
  taken numerically (:func:`averaged_rate`).

Limit cycles are the zeros of f in (-1, 1) (6.1); ``df/dmu < 0`` is stable
(6.4).
"""

from __future__ import annotations

import math
from typing import List, Optional, Tuple, Union, overload

import numpy as np

from gyro_sim.model.esg import U_XI, EsgParams, EsgRhs, k_from_rho_sigma, mat_vec

from . import FirstOrderCycle, cached_per_parameter_set, rho_deg_of_mu

__all__ = [
    "f",
    "slope",
    "averaged_rate",
    "closed_form_applies",
    "mu_star",
    "existence_ratio",
    "cycles",
    "DEFAULT_NODES",
    "GRID_POINTS",
]

#: Trapezoid nodes in sigma for :func:`averaged_rate`.  The drift torques
#: make ``u . w`` a trigonometric polynomial of degree 2 in sigma, which the
#: uniform rule integrates exactly from 3 nodes on; the body torques carry
#: ``1 / cos(alpha2)`` and are analytic away from gimbal lock, where the
#: rule converges geometrically.
DEFAULT_NODES = 256

#: Grid in rho (uniform, both poles excluded) on which zeros are bracketed.
GRID_POINTS = 2001

_Mu = Union[float, np.ndarray]


def _phi_terms(params: EsgParams) -> tuple[float, float]:
    """``(m21 sin(phi), m22 (1 - 3 sin^2 phi))``: the two coefficients of (5.1)."""
    s = math.sin(math.radians(params.latitude_deg))
    return params.m21 * s, params.m22 * (1.0 - 3.0 * s * s)


def closed_form_applies(params: EsgParams) -> bool:
    """True where the seed's formulas (5.1)/(7.7) give f exactly."""
    return params.base in ("polar", "equatorial") or (params.mc1 == 0.0 and params.mc2 == 0.0)


def _equatorial_mc1(params: EsgParams) -> float:
    # (7.7): only the equatorial base turns mc1 into a drift of mu; on a
    # polar base, and for mc2 on both, the body torque averages to zero.
    return params.mc1 if params.base == "equatorial" else 0.0


def averaged_rate(params: EsgParams, mu: float, nodes: int = DEFAULT_NODES) -> float:
    """``<u . w>`` over one turn of the generating solution (3.1), any base.

    Uniform trapezoid rule in sigma with ``nodes`` points at half-integer
    multiples of ``2 pi / nodes``: the grid keeps the symmetries sigma -> -sigma
    and sigma -> pi - sigma (for even ``nodes``) and never samples sigma = 0 or
    pi, where a polar base's generating cone mu = 0 meets gimbal lock and the
    body torque (7.2) is undefined.
    The spin axis on the generating cone is ``k_xi`` of (2.2); in base
    coordinates ``k_zeta = S k_xi`` fixes the gimbal angles (7.4), so the
    body torque (7.2) is the one the simulator applies.
    """
    if not -1.0 <= mu <= 1.0:
        raise ValueError(f"mu must be in [-1, 1], got {mu!r}")
    rhs = EsgRhs(params)
    w = rhs.spin_rate_fn()
    s = params.matrix
    u1, u2, u3 = mat_vec(s, U_XI)
    rho = math.acos(mu)
    total = 0.0
    for j in range(nodes):
        w1, w2, w3 = w(*mat_vec(s, k_from_rho_sigma(rho, 2.0 * math.pi * (j + 0.5) / nodes)))
        total += u1 * w1 + u2 * w2 + u3 * w3
    return total / nodes


def _closed_f(params: EsgParams, mu: np.ndarray) -> np.ndarray:
    a, b = _phi_terms(params)
    c = _equatorial_mc1(params)
    one = np.clip(1.0 - mu * mu, 0.0, None)
    return one * (a + b * mu) + c * np.sqrt(one)  # (5.1), (7.7)


def _closed_slope(params: EsgParams, mu: np.ndarray) -> np.ndarray:
    a, b = _phi_terms(params)
    c = _equatorial_mc1(params)
    one = np.clip(1.0 - mu * mu, 0.0, None)
    out = -2.0 * mu * (a + b * mu) + b * one
    if c:
        with np.errstate(divide="ignore", invalid="ignore"):
            out = out - c * mu / np.sqrt(one)
    return out


@overload
def f(params: EsgParams, mu: float) -> float: ...
@overload
def f(params: EsgParams, mu: np.ndarray) -> np.ndarray: ...


def f(params: EsgParams, mu: _Mu) -> _Mu:
    """The averaged slow rate ``mu' = f(mu)``: (5.1), (7.7), or numerically for a custom base."""
    arr = np.asarray(mu, dtype=float)
    if closed_form_applies(params):
        out = _closed_f(params, arr)
    else:
        out = np.vectorize(lambda m: averaged_rate(params, float(m)), otypes=[float])(arr)
    return float(out) if out.ndim == 0 else out


def slope(params: EsgParams, mu: float) -> float:
    """``df/dmu`` at ``mu`` in (-1, 1): analytic for the seed's schemes, else a central difference."""
    if closed_form_applies(params):
        return float(_closed_slope(params, np.asarray(mu, dtype=float)))
    # The numerical average is accurate to ~1e-15, so a step of 1e-5 leaves
    # ~1e-10 of truncation and ~1e-10 of round-off in the slope.
    d = min(1e-5, 0.5 * (1.0 - abs(mu)))
    return (averaged_rate(params, mu + d) - averaged_rate(params, mu - d)) / (2.0 * d)


def mu_star(params: EsgParams) -> Optional[float]:
    """Seed (6.2): ``mu* = m21 sin(phi) / (m22 (3 sin^2 phi - 1))``, if it satisfies (6.3).

    The only zero of (5.1) in (-1, 1): polar base, or no body torques.
    """
    a, b = _phi_terms(params)
    if b == 0.0:
        return None
    m = -a / b
    return m if abs(m) < 1.0 else None


def existence_ratio(latitude_deg: float) -> float:
    """The boundary of seed (6.3) in the (m21, m22) plane: ``|m22| = ratio |m21|``.

    (6.3) ``|m21 sin(phi)| < |m22 (3 sin^2 phi - 1)|`` is the condition for the
    zero (6.2) of (5.1) to lie in (-1, 1), so a first-order cycle exists
    strictly above the two lines ``m22 = +-ratio m21`` (in ``|m22|``) with
    ``ratio = |sin(phi)| / |3 sin^2 phi - 1|`` (polar base, or any base without
    body torques).  At ``sin^2 phi = 1/3`` the m22 term of (5.1) vanishes and
    no m22 makes a cycle: the ratio is infinite.
    """
    s = math.sin(math.radians(latitude_deg))
    d = abs(3.0 * s * s - 1.0)
    return math.inf if d == 0.0 else abs(s) / d


def _rho_grid_mu(points: int) -> np.ndarray:
    # Uniform in rho rather than mu: the zeros near the poles, where f carries
    # the factor (1 - mu^2), are as well resolved as those at the equator.
    rho = (np.arange(points) + 0.5) * (math.pi / points)
    return np.cos(rho)


def _scale(params: EsgParams) -> float:
    return abs(params.m21) + abs(params.m22) + abs(params.mc1) + abs(params.mc2)


def cycles(params: EsgParams, points: Optional[int] = None) -> List[FirstOrderCycle]:
    """Every zero of f in (-1, 1), ascending in mu, with its slope (6.1), (6.4); cached per
    parameter set (the exact search and the predictions both ask for a set's cycles).

    Zeros are bracketed by sign changes on a grid uniform in rho and found by
    Brent's method; a zero where f only touches the axis (a double root, the
    border between none and two cycles of (7.7)) is found as an extremum of f
    with ``|f| <= 1e-12 * scale`` and reported with ``slope = 0.0``: it is
    semi-stable, so not ``stable``.  If f vanishes identically (no
    non-conservative torques) every cone is neutral and there is no isolated
    cycle: the list is empty.
    """
    return list(_cycles(params, points))


@cached_per_parameter_set(maxsize=256)
def _cycles(params: EsgParams, points: Optional[int]) -> Tuple[FirstOrderCycle, ...]:
    if points is None:
        points = GRID_POINTS if closed_form_applies(params) else 361
    tol = 1e-12 * max(_scale(params), 1e-300)
    mus = _rho_grid_mu(points)[::-1]  # ascending
    vals = np.asarray(f(params, mus), dtype=float)
    if not np.any(np.abs(vals) > tol):
        return ()
    from scipy.optimize import brentq, minimize_scalar  # here: half a CPU-second of a start

    fn = lambda m: float(f(params, m))  # noqa: E731
    roots: List[float] = []
    tangents: List[float] = []
    for i in range(points - 1):
        a, b = vals[i], vals[i + 1]
        if a == 0.0:
            roots.append(float(mus[i]))
        elif a * b < 0.0:
            roots.append(brentq(fn, mus[i], mus[i + 1], xtol=1e-15, rtol=4.0 * np.finfo(float).eps))
    if vals[-1] == 0.0:
        roots.append(float(mus[-1]))
    # Double roots: an extremum of f that reaches zero without a sign change
    # between grid points.
    for i in range(1, points - 1):
        left, mid, right = vals[i - 1], vals[i], vals[i + 1]
        if (mid - left) * (right - mid) > 0.0 or not (mid * left > 0.0 and mid * right > 0.0):
            continue
        sign = 1.0 if mid > 0.0 else -1.0  # minimise |f| from the side it stays on
        res = minimize_scalar(lambda m: sign * fn(m), bounds=(mus[i - 1], mus[i + 1]), method="bounded",
                              options={"xatol": 1e-13})
        if abs(fn(res.x)) <= tol:
            tangents.append(float(res.x))
    out: List[FirstOrderCycle] = []
    for m in sorted(roots):
        if any(abs(m - t) < 1e-6 for t in tangents):
            continue  # round-off split a double root in two: keep the tangency
        if out and abs(m - out[-1].mu) < 1e-12:
            continue
        out.append(_cycle(params, m, slope(params, m)))
    out.extend(_cycle(params, t, 0.0) for t in tangents)
    return tuple(sorted(out, key=lambda c: c.mu))


def _cycle(params: EsgParams, mu: float, s: float) -> FirstOrderCycle:
    return FirstOrderCycle(mu=mu, rho_deg=rho_deg_of_mu(mu), slope=float(s))
