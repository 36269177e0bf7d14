"""Closed orbits of the full model: fixed points of the return map on sigma = 0.

The section is the half-plane ``sigma = SECTION_SIGMA`` of the Earth frame
(``k2 = 0, k1 > 0``), crossed with sigma decreasing, as the generating
solution (3.1) ``sigma = -tau`` does.  While ``sigma' < 0`` the phase itself
can be the independent variable: from (2.4) and (2.1),

    dmu/dsigma = mu' / sigma',   dtau/dsigma = 1 / sigma',
    d(int rho dtau)/dsigma = rho / sigma',

integrated from sigma = 0 to -2 pi.  One revolution is then a fixed
interval: no event location, and the return time and the time-weighted
mean of rho come out of the same integration.  ``mu'`` and ``sigma'`` are
taken from the simulator's own right-hand side ``w = dk/dtau``
(:meth:`~gyro_sim.model.esg.EsgRhs.spin_rate_fn`, torques (4.2) and (7.2)),
``mu' = w3`` and ``sigma' = (k1 w2 - k2 w1) / (k1^2 + k2^2)`` in xi.

Near the poles sigma is undefined and the axis need not wind around
Earth's axis at all; where ``sigma'`` would come within
:data:`SIGMA_RATE_MIN` of zero, or the axis within :data:`SIN_RHO_MIN` of a
pole, the map is reported as not existing.
"""

from __future__ import annotations

import functools
import math
from typing import Callable, Iterable, List, Optional, Sequence, Tuple

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq, minimize_scalar

from gyro_sim.model.esg import EsgParams, EsgRhs, mat_t_vec, mat_vec

from . import SECTION_SIGMA, ExactCycle, first_order, rho_deg_of_mu

__all__ = [
    "return_map",
    "cycles",
    "RTOL",
    "ATOL",
    "SCAN_RTOL",
    "SIGMA_RATE_MIN",
    "SIN_RHO_MIN",
    "MAX_EVALUATIONS",
    "SCAN_RHO_DEG",
]

#: solve_ivp tolerances (DOP853).  The map then agrees with an independent
#: integration of the vector form in tau with event location to ~1e-12 in mu
#: (test_exact.py).
RTOL = 1e-12
ATOL = 1e-13
#: Looser tolerances for the scan, which only needs the sign of P(mu) - mu;
#: every bracket is re-evaluated at RTOL before it is solved.
SCAN_RTOL = 1e-9
SCAN_ATOL = 1e-10
#: The map exists only while sigma' <= -SIGMA_RATE_MIN along the whole turn
#: (the generating solution has sigma' = -1) ...
SIGMA_RATE_MIN = 0.1
#: ... and the axis stays at least this far (sin rho) from the poles.  Body
#: torques on an equatorial base, whose gimbal locks at the poles, can drive
#: the axis into a pole in finite time with sigma' still near -1.
SIN_RHO_MIN = 1e-3
#: Right-hand-side evaluations allowed for one turn (a smooth turn takes ~400).
MAX_EVALUATIONS = 20000
#: Scan grid for fixed points: rho from 1 to 179 degrees in steps of 2.
SCAN_RHO_DEG: Tuple[float, ...] = tuple(1.0 + 2.0 * i for i in range(90))

# |P(mu) - mu| below this is integration noise (at SCAN_RTOL), not a sign.
_G_NOISE = 1e-9
# Step of the central difference for the multiplier P'(mu*): the map is
# accurate to ~1e-12, so this leaves ~1e-7 in the multiplier.
_D_MU = 1e-5


class _NoReturn(Exception):
    """The orbit leaves the region where sigma is a good clock."""


def _sigma_rhs(params: EsgParams) -> Callable[[float, Sequence[float]], Tuple[float, float, float]]:
    s = params.matrix
    w = EsgRhs(params).spin_rate_fn()
    sqrt, sin, cos, atan2 = math.sqrt, math.sin, math.cos, math.atan2
    budget = [MAX_EVALUATIONS]

    def rhs(sigma: float, y: Sequence[float]) -> Tuple[float, float, float]:
        budget[0] -= 1
        mu = y[0]
        r = sqrt(max(0.0, 1.0 - mu * mu))
        if r < SIN_RHO_MIN or budget[0] < 0:
            raise _NoReturn
        cs, ss = cos(sigma), sin(sigma)
        w1, w2, w3 = mat_t_vec(s, w(*mat_vec(s, (r * cs, r * ss, mu))))
        sigma_rate = (cs * w2 - ss * w1) / r  # seed (2.4), second line
        if sigma_rate > -SIGMA_RATE_MIN:
            raise _NoReturn
        dtau = 1.0 / sigma_rate
        return w3 * dtau, dtau, atan2(r, mu) * dtau

    return rhs


def _one_turn(params: EsgParams, mu: float, rtol: float = RTOL,
              atol: float = ATOL) -> Optional[Tuple[float, float, float]]:
    if not -1.0 < mu < 1.0:
        return None
    try:
        sol = solve_ivp(_sigma_rhs(params), (SECTION_SIGMA, SECTION_SIGMA - 2.0 * math.pi), (mu, 0.0, 0.0),
                        method="DOP853", rtol=rtol, atol=atol)
    except _NoReturn:
        return None
    if sol.status != 0:
        return None
    mu_next, period, rho_int = (float(v) for v in sol.y[:, -1])
    if not (-1.0 < mu_next < 1.0 and period > 0.0) or not all(map(math.isfinite, (mu_next, period, rho_int))):
        return None
    return mu_next, period, rho_int / period


def return_map(params: EsgParams, mu: float) -> Optional[Tuple[float, float, float]]:
    """``(mu_next, period_tau, mean_rho_deg)`` of one return to the section, or None.

    Starting from ``k = (sin rho, 0, cos rho)`` (``mu = cos rho``) on the
    section, integrate the full model (2.1) until sigma has decreased by
    2 pi.  ``period_tau`` is the return time; ``mean_rho_deg`` the
    time-weighted mean of rho over it.  None where the map does not exist:
    ``|mu| >= 1``, or the orbit comes so near a pole that sigma stops
    decreasing (``sigma' > -SIGMA_RATE_MIN``) or ``sin(rho) < SIN_RHO_MIN``.
    """
    out = _one_turn(params, float(mu))
    if out is None:
        return None
    return out[0], out[1], math.degrees(out[2])


def _g(params: EsgParams, mu: float, rtol: float = RTOL, atol: float = ATOL) -> Optional[float]:
    out = _one_turn(params, mu, rtol, atol)
    return None if out is None else out[0] - mu


def _g_strict(params: EsgParams) -> Callable[[float], float]:
    def g(mu: float) -> float:
        v = _g(params, mu)
        if v is None:
            raise _NoReturn
        return v

    return g


def _brackets(mus: Sequence[float], vals: Sequence[Optional[float]]) -> Iterable[Tuple[float, float]]:
    """Intervals of consecutive grid points where P(mu) - mu changes sign."""
    for i in range(len(mus) - 1):
        a, b = vals[i], vals[i + 1]
        if a is None or b is None or (abs(a) < _G_NOISE and abs(b) < _G_NOISE):
            continue
        if a * b <= 0.0:
            yield mus[i], mus[i + 1]


def _dip_brackets(params: EsgParams, mus: Sequence[float],
                  vals: Sequence[Optional[float]]) -> Iterable[Tuple[float, float]]:
    """Pairs of zeros hidden between grid points: a local minimum of |g| that crosses zero."""
    g = _g_strict(params)
    for i in range(1, len(mus) - 1):
        left, mid, right = vals[i - 1], vals[i], vals[i + 1]
        if left is None or mid is None or right is None:
            continue
        if not (left * mid > 0.0 and mid * right > 0.0 and abs(mid) < abs(left) and abs(mid) < abs(right)):
            continue
        sign = 1.0 if mid > 0.0 else -1.0
        try:
            res = minimize_scalar(lambda m: sign * g(m), bounds=(mus[i - 1], mus[i + 1]), method="bounded",
                                  options={"xatol": 1e-10})
        except _NoReturn:
            continue
        if sign * res.fun < -_G_NOISE:
            yield mus[i - 1], float(res.x)
            yield float(res.x), mus[i + 1]


def _cycle_at(params: EsgParams, mu: float) -> Optional[ExactCycle]:
    orbit = _one_turn(params, mu)
    d = min(_D_MU, 0.5 * (1.0 - abs(mu)))
    up, down = _one_turn(params, mu + d), _one_turn(params, mu - d)
    if orbit is None or up is None or down is None:
        return None
    multiplier = (up[0] - down[0]) / (2.0 * d)
    return ExactCycle(
        section_mu=mu,
        section_rho_deg=rho_deg_of_mu(mu),
        mean_rho_deg=math.degrees(orbit[2]),
        period_tau=orbit[1],
        multiplier=multiplier,
    )


@functools.lru_cache(maxsize=64)
def _cycles(params: EsgParams) -> Tuple[ExactCycle, ...]:
    # The grid, plus points around each first-order cycle: a pair of close
    # cycles that first order predicts is bracketed even inside one grid cell.
    grid = {math.cos(math.radians(r)) for r in SCAN_RHO_DEG}
    for c in first_order.cycles(params):
        for d in (-0.02, -0.005, 0.0, 0.005, 0.02):
            if abs(c.mu + d) < 1.0:
                grid.add(c.mu + d)
    mus = sorted(grid)
    vals = [_g(params, m, SCAN_RTOL, SCAN_ATOL) for m in mus]
    defined = [abs(v) for v in vals if v is not None]
    if not defined or max(defined) < _G_NOISE:
        return ()  # no map, or no torque: every cone closes and none is isolated
    g = _g_strict(params)
    roots: List[float] = []
    for a, b in [*_brackets(mus, vals), *_dip_brackets(params, mus, vals)]:
        try:
            ga, gb = g(a), g(b)
            if ga == 0.0:
                root = a
            elif gb == 0.0:
                root = b
            elif ga * gb > 0.0:
                continue
            else:
                root = brentq(g, a, b, xtol=1e-14, rtol=4.0 * np.finfo(float).eps)
        except _NoReturn:
            continue  # a bracket whose interior reaches the pole
        if all(abs(root - r) > 1e-9 for r in roots):
            roots.append(root)
    found = (_cycle_at(params, r) for r in sorted(roots))
    return tuple(c for c in found if c is not None)


def cycles(params: EsgParams) -> List[ExactCycle]:
    """Every fixed point of the return map in (-1, 1), ascending in mu.

    ``P(mu) - mu`` is scanned on :data:`SCAN_RHO_DEG` and around each
    first-order cycle; sign changes are bracketed and solved with Brent's
    method, and local dips of ``|P(mu) - mu|`` are searched for a hidden
    pair of zeros.  The multiplier is ``P'(mu*)`` by a central difference;
    ``|P'| < 1`` is stable.  Cycles where the map does not exist (near the
    poles) are not reported.  Results are cached per parameter set.
    """
    try:
        hash(params)
    except TypeError:  # e.g. base_rpy_deg given as a list
        return list(_cycles.__wrapped__(params))
    return list(_cycles(params))
