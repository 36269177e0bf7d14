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
taken from the simulator's equations for ``w = dk/dtau``
(:func:`~gyro_sim.model.esg.spin_rate_array_fn`, torques (4.2) and (7.2)),
``mu' = w3`` and ``sigma' = (k1 w2 - k2 w1) / (k1^2 + k2^2)`` in xi: one right-hand
side, :func:`gyro_sim.theory.section_map.sigma_rates`, for every integration of it.

Near the poles sigma is undefined and the axis need not wind around
Earth's axis at all; where ``sigma'`` would come within
:data:`SIGMA_RATE_MIN` of zero, or the axis within :data:`SIN_RHO_MIN` of a
pole, the map is reported as not existing.

Two integrations of the same turn: :func:`return_map` uses scipy's
``solve_ivp`` (DOP853), one turn at a time, the cycle search
(:func:`cycles`, :func:`cycles_batch`) :func:`gyro_sim.theory.section_map.turns`,
the same method and error control vectorised over lanes, so that each stage
of the search (about a hundred scan points per parameter set, then the
brackets, each root iterate, the multipliers' neighbours) is one numpy
integration for every parameter set of a batch.  Their turns agree to
about 1e-13 in mu, and every cycle found is checked against
:func:`return_map` (test_exact.py).
"""

from __future__ import annotations

import math
from collections import defaultdict
from typing import Callable, Dict, Hashable, Iterable, List, Optional, Sequence, Tuple, Union

import numpy as np

from gyro_sim.model.esg import TORQUE_NAMES, EsgParams

from . import SECTION_SIGMA, ExactCycle, cached_per_parameter_set, first_order, rho_deg_of_mu
from .section_map import (
    ATOL,
    MAX_EVALUATIONS,
    RTOL,
    SCAN_ATOL,
    SCAN_RTOL,
    SIGMA_RATE_MIN,
    SIN_RHO_MIN,
    sigma_rates,
    turns,
)

__all__ = [
    "return_map",
    "cycles",
    "cycles_batch",
    "RTOL",
    "ATOL",
    "SCAN_RTOL",
    "SIGMA_RATE_MIN",
    "SIN_RHO_MIN",
    "MAX_EVALUATIONS",
    "SCAN_RHO_DEG",
]

#: Scan grid for fixed points: rho from 1 to 179 degrees in steps of 2.
SCAN_RHO_DEG: Tuple[float, ...] = tuple(1.0 + 2.0 * i for i in range(90))

# |P(mu) - mu| below this is integration noise (at SCAN_RTOL), not a sign.
_G_NOISE = 1e-9
# Step of the central difference for the multiplier P'(mu*): the map is
# accurate to ~1e-12, so this leaves ~1e-7 in the multiplier.
_D_MU = 1e-5


class _NoReturn(Exception):
    """The orbit leaves the region where sigma is a good clock."""


def _sigma_rhs(params: EsgParams) -> Callable[[float, np.ndarray], Tuple[float, float, float]]:
    """:func:`~gyro_sim.theory.section_map.sigma_rates` for one state, as solve_ivp calls it;
    raises :class:`_NoReturn` where the map does not exist or after ``MAX_EVALUATIONS`` calls."""
    f = sigma_rates(params)
    budget = [MAX_EVALUATIONS]

    def rhs(sigma: float, y: np.ndarray) -> Tuple[float, float, float]:
        budget[0] -= 1
        if budget[0] < 0:
            raise _NoReturn
        rates, bad = f(sigma, y)  # y of shape (3,): the plain-float path
        if bad:
            raise _NoReturn
        return rates

    return rhs


def _one_turn(params: EsgParams, mu: float, rtol: float = RTOL,
              atol: float = ATOL) -> Optional[Tuple[float, float, float]]:
    if not -1.0 < mu < 1.0:
        return None
    try:
        from scipy.integrate import solve_ivp  # here: scipy.integrate is half a second of a process's start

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
        from scipy.optimize import minimize_scalar  # here: half a CPU-second of a start

        try:
            res = minimize_scalar(lambda m: sign * g(m), bounds=(mus[i - 1], mus[i + 1]), method="bounded",
                                  options={"xatol": 1e-10})
        except _NoReturn:
            continue
        if sign * res.fun < -_G_NOISE:
            yield mus[i - 1], float(res.x)
            yield float(res.x), mus[i + 1]


#: Tolerances of the roots: Brent's (scipy's brentq) at these values.
_XTOL, _RTOL_ROOT = 1e-14, 4.0 * np.finfo(float).eps
_MAX_ROOT_ITERATIONS = 100

Result = Union[Tuple[ExactCycle, ...], BaseException]


class _Lanes:
    """Turns of many (point, mu) pairs of one base group: torques gathered per lane."""

    def __init__(self, base: EsgParams, torques: np.ndarray):
        self.base = base
        self.torques = torques  # (points, 6)

    def run(self, points: Sequence[int], mus: Sequence[float], rtol: float = RTOL,
            atol: float = ATOL) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        idx = np.asarray(points, dtype=int)
        mu = np.asarray(mus, dtype=float)
        if not idx.size:
            empty = np.zeros(0)
            return empty, empty, empty, np.zeros(0, dtype=bool)
        tq = self.torques[idx]
        return turns(self.base, [tq[:, j] for j in range(tq.shape[1])], mu, rtol, atol)


def _scan_grid(params: EsgParams) -> List[float]:
    """The scan points: the grid, plus points around each first-order cycle (a pair of close
    cycles that first order predicts is bracketed even inside one grid cell)."""
    grid = {math.cos(math.radians(r)) for r in SCAN_RHO_DEG}
    for c in first_order.cycles(params):
        for d in (-0.02, -0.005, 0.0, 0.005, 0.02):
            if abs(c.mu + d) < 1.0:
                grid.add(c.mu + d)
    return sorted(grid)


def _group_cycles(params: Sequence[EsgParams]) -> List[Result]:
    """:func:`cycles_batch` of sets sharing one base."""
    n = len(params)
    lanes = _Lanes(params[0], np.array([[float(getattr(p, name)) for name in TORQUE_NAMES] for p in params]))
    out: List[Result] = [()] * n
    # 1. the scan, at exact's scan tolerance
    grids = [_scan_grid(p) for p in params]
    pts = [i for i, g in enumerate(grids) for _ in g]
    mu_next, _, _, ok = lanes.run(pts, [m for g in grids for m in g], SCAN_RTOL, SCAN_ATOL)
    g_all = [None if not good else float(m1 - m0) for m0, m1, good in
             zip((m for g in grids for m in g), mu_next, ok)]
    brackets: List[Tuple[int, float, float]] = []
    start = 0
    for i, grid in enumerate(grids):
        vals = g_all[start:start + len(grid)]
        start += len(grid)
        defined = [abs(v) for v in vals if v is not None]
        if not defined or max(defined) < _G_NOISE:
            continue  # no map, or no torque: no isolated cycle
        brackets += [(i, a, b) for a, b in _brackets(grid, vals)]
        # a local dip of |g| between grid points may hide a pair of zeros (rare: searched one by one)
        brackets += [(i, a, b) for a, b in _dip_brackets(params[i], grid, vals)]
    # 2. the brackets' end points at full accuracy
    roots: Dict[int, List[float]] = defaultdict(list)
    if brackets:
        who = [i for i, _, _ in brackets]
        ends = lanes.run(who + who, [a for _, a, _ in brackets] + [b for _, _, b in brackets])
        nb = len(brackets)
        ga = np.where(ends[3][:nb], ends[0][:nb] - np.array([a for _, a, _ in brackets]), np.nan)
        gb = np.where(ends[3][nb:], ends[0][nb:] - np.array([b for _, _, b in brackets]), np.nan)
        found = np.full(nb, np.nan)
        for j, (_, a, b) in enumerate(brackets):
            if ga[j] == 0.0:
                found[j] = a
            elif gb[j] == 0.0:
                found[j] = b
        open_ = np.flatnonzero(np.isnan(found) & (ga * gb < 0.0))  # NaN (no map) compares False
        found[open_] = _illinois(lanes, [brackets[j] for j in open_], ga[open_], gb[open_])
        for j, (i, _, _) in enumerate(brackets):
            root = found[j]
            if not np.isnan(root) and all(abs(root - r) > 1e-9 for r in roots[i]):
                roots[i].append(float(root))
    # 3. the cycles: mean rho and period of the orbit, multiplier by a central difference
    at = [(i, r) for i in sorted(roots) for r in sorted(roots[i])]
    if at:
        ds = [min(_D_MU, 0.5 * (1.0 - abs(r))) for _, r in at]
        who = [i for i, _ in at]
        mu_n, period, mean, ok = lanes.run(who * 3, [r for _, r in at] + [r + d for (_, r), d in zip(at, ds)]
                                           + [r - d for (_, r), d in zip(at, ds)])
        m = len(at)
        per_point: Dict[int, List[ExactCycle]] = defaultdict(list)
        for j, ((i, r), d) in enumerate(zip(at, ds)):
            if not (ok[j] and ok[m + j] and ok[2 * m + j]):
                continue
            per_point[i].append(ExactCycle(
                section_mu=r, section_rho_deg=rho_deg_of_mu(r), mean_rho_deg=math.degrees(float(mean[j])),
                period_tau=float(period[j]), multiplier=float((mu_n[m + j] - mu_n[2 * m + j]) / (2.0 * d))))
        for i, found_cycles in per_point.items():
            out[i] = tuple(found_cycles)
    return out


def _illinois(lanes: _Lanes, brackets: Sequence[Tuple[int, float, float]], ga: np.ndarray,
              gb: np.ndarray) -> np.ndarray:
    """Roots of ``g`` in each bracket ``(point, a, b)`` with ``g(a) g(b) < 0``, to Brent's tolerance
    (:data:`_XTOL`, :data:`_RTOL_ROOT`); NaN where the map stops existing inside a bracket (skipped)."""
    who = np.array([i for i, _, _ in brackets], dtype=int)
    a = np.array([x for _, x, _ in brackets], dtype=float)
    b = np.array([x for _, _, x in brackets], dtype=float)
    fa, fb = ga.astype(float).copy(), gb.astype(float).copy()
    root = np.full(a.size, np.nan)
    live = np.ones(a.size, dtype=bool)
    for _ in range(_MAX_ROOT_ITERATIONS):
        idx = np.flatnonzero(live)
        if not idx.size:
            break
        converged = np.abs(b[idx] - a[idx]) <= 2.0 * (_XTOL + _RTOL_ROOT * np.abs(b[idx]))
        root[idx[converged]] = b[idx[converged]]  # the last iterate
        live[idx[converged]] = False
        idx = idx[~converged]
        if not idx.size:
            break
        c = b[idx] - fb[idx] * (b[idx] - a[idx]) / (fb[idx] - fa[idx])
        lo, hi = np.minimum(a[idx], b[idx]), np.maximum(a[idx], b[idx])
        c = np.where((c > lo) & (c < hi), c, 0.5 * (a[idx] + b[idx]))  # false position left the bracket
        mu_next, _, _, ok = lanes.run(who[idx], c)
        fc = mu_next - c
        lost = ~ok
        live[idx[lost]] = False
        hit = ok & (fc == 0.0)
        root[idx[hit]] = c[hit]
        live[idx[hit]] = False
        step = ok & ~hit
        j = idx[step]
        c, fc = c[step], fc[step]
        same = fc * fb[j] > 0.0
        # a new point on b's side: b moves, and a's value is halved (Illinois), so a moves next
        fa[j[same]] *= 0.5
        a[j[~same]], fa[j[~same]] = b[j[~same]], fb[j[~same]]
        b[j], fb[j] = c, fc
    root[live] = b[live]  # out of iterations: the last iterate
    return root


def cycles_batch(params: Sequence[EsgParams]) -> List[Result]:
    """:func:`cycles` of each parameter set of ``params``, as a tuple, or the exception its search raised.

    The sets are searched together: sets sharing a base, latitude and base orientation share
    each stage's one vectorised integration (:func:`gyro_sim.theory.section_map.turns`); a
    campaign's batch of 64 costs about a tenth of searching them one by one.
    """
    out: List[Result] = [()] * len(params)
    groups: Dict[Hashable, List[int]] = defaultdict(list)
    for i, p in enumerate(params):
        groups[(p.base, tuple(p.base_rpy_deg), p.latitude_deg)].append(i)
    for members in groups.values():
        try:
            results = _group_cycles([params[i] for i in members])
        except Exception as exc:  # noqa: BLE001 - a group that breaks is each point's result
            results = [exc] * len(members)
        for i, r in zip(members, results):
            out[i] = r
    return out


@cached_per_parameter_set(maxsize=64)
def _cycles(params: EsgParams) -> Tuple[ExactCycle, ...]:
    (found,) = cycles_batch([params])
    if isinstance(found, BaseException):
        raise found
    return found


def cycles(params: EsgParams) -> List[ExactCycle]:
    """Every fixed point of the return map in (-1, 1), ascending in mu.

    ``P(mu) - mu`` is scanned on :data:`SCAN_RHO_DEG` and around each
    first-order cycle; sign changes are bracketed and solved to Brent's
    tolerance (by the Illinois variant of false position, which keeps the
    bracket), and local dips of ``|P(mu) - mu|`` are searched for a hidden
    pair of zeros.  The multiplier is ``P'(mu*)`` by a central difference;
    ``|P'| < 1`` is stable.  Cycles where the map does not exist (near the
    poles) are not reported.  Results are cached per parameter set.  The turns
    are :func:`gyro_sim.theory.section_map.turns` (:func:`cycles_batch` searches many sets at once).
    """
    return list(_cycles(params))
