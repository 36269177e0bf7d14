"""The likelihood of the noise terms' variances given Allan variances: its bounded minimum and
its profile intervals (pure numpy; scipy's Brent root finder for the intervals' ends).

:class:`NoiseLikelihood` is ``-log L`` of the variance coefficients ``c >= 0`` of a model
``sigma^2(tau_i) = sum_j x_ij c_j`` when each Allan variance estimate is its expectation times
``chi^2_nu / nu`` (the taus taken as independent); :meth:`NoiseLikelihood.best` minimises it within
the bounds, and :func:`profile_interval` gives a coefficient's 95% profile-likelihood interval.
:mod:`gyro_monitor.residual_noise` builds the model (which terms, their basis, the degrees of
freedom) and reads the terms off; docs/noise.md gives the model, the method and its calibration.
"""

from __future__ import annotations

import math
from itertools import combinations
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np

from .verdict import Z95

__all__ = ["LR95", "MAX_UNKNOWNS", "NoiseLikelihood", "nonnegative_quadratic_minimum", "profile_interval"]

#: the likelihood-ratio bound of a 95% profile interval: chi^2 of one degree of freedom, Z95^2
LR95 = Z95 * Z95
#: the most coefficients :func:`nonnegative_quadratic_minimum` (and so the likelihood) serves
MAX_UNKNOWNS = 3


class NoiseLikelihood:
    """-log L of the variance coefficients ``c >= 0`` (scaled to order 1), up to a constant."""

    def __init__(self, avar: np.ndarray, basis: np.ndarray, edf: np.ndarray):
        self.scale = np.max(avar) / np.max(basis, axis=0)
        self.x = basis * self.scale / np.max(avar)
        self.v = avar / np.max(avar)
        self.nu = edf

    def value(self, mu: np.ndarray) -> float:
        """-log L at the model variances ``mu`` (``x @ c``)."""
        if mu.min() <= 0.0:
            return math.inf
        return 0.5 * float(self.nu @ (np.log(mu) + self.v / mu))

    def weights(self, mu: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Per tau, at the model variances ``mu``: Fisher scoring's weights ``nu / (2 mu^2)`` (the expected
        information) and the observed information's ``nu (2 v - mu) / (2 mu^3)`` (-log L's Hessian is
        ``x' diag(.) x``)."""
        w = self.nu / (2.0 * mu * mu)
        return w, w * (2.0 * self.v - mu) / mu

    def wald_sd(self, c: np.ndarray, j: int) -> Optional[float]:
        """The sd of ``c[j]`` from the observed information at ``c`` over the coefficients > 0 (and ``j``):
        the quadratic model of the profile, to bracket its interval; None where it has no minimum."""
        mu = self.x @ c
        if mu.min() <= 0.0:
            return None
        cols = [k for k in range(len(c)) if c[k] > 0.0 or k == j]
        x = self.x[:, cols]
        hessian = (x.T * self.weights(mu)[1]) @ x
        try:
            var = float(np.linalg.inv(hessian)[cols.index(j), cols.index(j)])
        except np.linalg.LinAlgError:
            return None
        return math.sqrt(var) if var > 0.0 and math.isfinite(var) else None

    def best(self, fixed: Optional[Tuple[int, float]] = None, start: Optional[np.ndarray] = None) -> \
            Tuple[float, np.ndarray]:
        """The minimum over ``c >= 0`` (with ``c[j] = value`` held for ``fixed = (j, value)``).

        Newton's method with the bounds, each step the minimum over ``c >= 0`` of the quadratic model
        of -log L (:func:`nonnegative_quadratic_minimum`).  Where the Hessian is not positive definite
        (far from the minimum) the step is Fisher scoring's instead, the expected Hessian, which for
        this likelihood (a gamma model with identity link) is iteratively reweighted least squares
        with weights ``nu / (2 mu^2)``.  A step that does not lower -log L is halved."""
        n = self.x.shape[1]
        free = [j for j in range(n) if fixed is None or j != fixed[0]]
        x = self.x[:, free]
        held = np.zeros(len(self.v)) if fixed is None else self.x[:, fixed[0]] * fixed[1]
        y = self.v - held

        def whole(z: np.ndarray) -> np.ndarray:
            c = np.zeros(n)
            c[free] = z
            if fixed is not None:
                c[fixed[0]] = fixed[1]
            return c

        def step_from(z: Optional[np.ndarray], mu: np.ndarray) -> np.ndarray:
            # Fisher scoring's quadratic model: sum nu / (2 mu^2) (y - x z)^2 / 2
            w, observed = self.weights(mu)
            xw = x.T * w
            if z is not None:
                # Newton's: the Hessian x' diag(observed) x, the gradient x' nu (mu - v) / (2 mu^2)
                hessian = (x.T * observed) @ x
                newton = nonnegative_quadratic_minimum(hessian, hessian @ z - xw @ (mu - self.v))
                if newton is not None:
                    return newton
            fisher = nonnegative_quadratic_minimum(xw @ x, xw @ y)
            return np.zeros(x.shape[1]) if fisher is None else fisher

        z = None if start is None else np.array(start[free], dtype=float)  # >= 0: a point of this problem too
        value = math.inf if z is None else self.value(x @ z + held)
        if not math.isfinite(value):
            # no start, or one where a model variance is 0 (the white term held at 0 from a solution
            # without the others): the steps below could not be compared with it
            z = step_from(None, self.v)
            value = self.value(x @ z + held)
        for _ in range(200):
            mu = np.maximum(x @ z + held, 1e-12)  # the data are scaled to a largest variance of 1
            step = step_from(z, mu)
            new = self.value(x @ step + held)
            tolerance = 1e-12 * abs(value) + 1e-15
            for _ in range(30):
                if new <= value + tolerance:  # not worse but for rounding: no halving (it could not tell)
                    break
                step = 0.5 * (z + step)
                new = self.value(x @ step + held)
            done = value - new <= tolerance
            if new <= value:
                z, value = step, new
            if done:
                break
        return value, whole(z)


def _subsets(p: int) -> Tuple[Tuple[int, ...], ...]:
    """Every non-empty subset of ``range(p)``, the largest first."""
    return tuple(sorted((s for k in range(1, p + 1) for s in combinations(range(p), k)), key=len, reverse=True))


#: the subsets of unknowns nonnegative_quadratic_minimum tries, for each number of unknowns it serves
_SUBSETS = {p: _subsets(p) for p in range(1, MAX_UNKNOWNS + 1)}


def _cholesky_solve(a: List[List[float]], b: List[float]) -> Optional[List[float]]:
    """``a z = b`` for a small symmetric ``a``, in floats (a numpy call costs more than the whole of it
    at this size); None unless ``a`` is positive definite."""
    n = len(b)
    if n == 1:
        return [b[0] / a[0][0]] if a[0][0] > 0.0 else None
    if n == 2:
        det = a[0][0] * a[1][1] - a[0][1] * a[1][0]
        if not (a[0][0] > 0.0 and det > 1e-14 * a[0][0] * a[1][1]):
            return None
        return [(a[1][1] * b[0] - a[0][1] * b[1]) / det, (a[0][0] * b[1] - a[1][0] * b[0]) / det]
    low = [[0.0] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1):
            s = a[i][j] - sum(low[i][k] * low[j][k] for k in range(j))
            if i == j:
                if not s > 1e-14 * abs(a[i][i]):
                    return None
                low[i][i] = math.sqrt(s)
            else:
                low[i][j] = s / low[j][j]
    y = [0.0] * n
    for i in range(n):
        y[i] = (b[i] - sum(low[i][k] * y[k] for k in range(i))) / low[i][i]
    z = [0.0] * n
    for i in reversed(range(n)):
        z[i] = (y[i] - sum(low[k][i] * z[k] for k in range(i + 1, n))) / low[i][i]
    return z


def nonnegative_quadratic_minimum(g: np.ndarray, b: np.ndarray) -> Optional[np.ndarray]:
    """``argmin_{z >= 0} z' g z / 2 - b' z`` for a positive definite ``g`` of three unknowns or fewer,
    exactly; None if ``g`` is not positive definite.

    The problem is convex, so its minimum is the unconstrained one over the unknowns where it is
    nonzero: of the subsets whose unconstrained minimum is >= 0, the one lowering the objective the
    most (by ``b . z / 2`` from z = 0), or z = 0 if none does.  For ``g = x' W x``, ``b = x' W y`` it
    is the non-negative least squares ``argmin_{z >= 0} sum w (y - x z)^2``; in floats, it costs a
    fifth of scipy.optimize.nnls on the same problem (most of which checks its input)."""
    p = len(b)
    if p == 0:
        return np.zeros(0)
    gl, bl = g.tolist(), b.tolist()
    best, gain = [0.0] * p, 0.0
    for cols in _SUBSETS[p]:
        z = _cholesky_solve([[gl[i][j] for j in cols] for i in cols], [bl[i] for i in cols])
        if z is None:
            if len(cols) == p:
                return None  # not positive definite
            continue
        if min(z) < 0.0:
            continue
        new = sum(bl[i] * zi for i, zi in zip(cols, z))
        if new > gain:
            best, gain = [0.0] * p, new
            for i, zi in zip(cols, z):
                best[i] = zi
            if len(cols) == p:
                break  # the unconstrained minimum is >= 0: nothing constrained does better
    return np.array(best)


def profile_interval(lik: NoiseLikelihood, j: int, best: float, c: np.ndarray) -> Tuple[float, float, float]:
    """The 95% profile-likelihood interval of coefficient ``j`` (scaled units; lower 0 if it reaches 0)
    and the likelihood-ratio statistic of ``c[j] = 0``.  Each profile point starts from the solution
    at the nearest point already worked out (Newton's method then takes two or three steps).

    Each end is bracketed first from the quadratic model of the profile about the estimate (the
    observed information's sd, :meth:`NoiseLikelihood.wald_sd`), then found by Brent's method within the
    bracket, to 1e-4 of its value: a bracket from the model takes half the profile points that one
    from 0 or from twice the estimate did."""
    from scipy.optimize import brentq  # here: half a CPU-second of a start

    solved = {float(c[j]): c}
    #: each point's excess, worked out once: the root finder asks again for its bracket's ends
    known: Dict[float, float] = {}

    def excess(value: float) -> float:
        if value not in known:
            start = solved[min(solved, key=lambda done: abs(done - value))]
            minimum, solved[value] = lik.best((j, value), start)
            known[value] = 2.0 * (minimum - best) - LR95
        return known[value]

    hat = float(c[j])
    known[hat] = -LR95
    at_zero = excess(0.0)
    sd = lik.wald_sd(c, j)
    lower = 0.0
    if at_zero > 0.0 and hat > 0.0:
        inside, outside = _bracket(excess, hat, -(sd if sd is not None else hat), 0.0)
        lower = brentq(excess, outside, inside, rtol=1e-4)
    inside, outside = _bracket(excess, hat, sd if sd is not None else max(hat, 1e-6), 1e12)
    if outside is None:
        return lower, math.inf, at_zero + LR95
    return lower, brentq(excess, inside, outside, rtol=1e-4), at_zero + LR95


def _bracket(excess: Callable[[float], float], hat: float, sd: float, limit: float) -> Tuple[float, Optional[float]]:
    """``(inside, outside)``: two points on one side of ``hat`` (towards ``limit``, 0 or a large
    number) with ``excess(inside) < 0 <= excess(outside)``; ``outside`` None if none is found before
    ``limit``.  The first try is the quadratic model's end, ``hat + 1.96 sd``, 2% further out (``sd``
    signed by the side); each next one is the model's end refitted through the last point, 5% beyond
    it and at least 1.25 times as far from ``hat``.  At ``limit`` 0 the excess there is known to be
    >= 0."""
    inside = hat
    step = math.copysign(max(1.02 * math.sqrt(LR95) * abs(sd), 1e-6 * max(hat, 1e-6)), sd)
    while True:  # ends: the step grows by 1.25 at least, towards 0 or the limit
        v = hat + step
        if limit == 0.0 and v <= 0.0:
            return inside, 0.0
        if limit > 0.0 and v > limit:
            return inside, None
        e = excess(v)
        if e >= 0.0:
            return inside, v
        inside = v
        # the quadratic model through (hat, -LR95) and (v, e): its end, 5% beyond (at least 1.25 times as far)
        grow = math.sqrt(LR95 / max(e + LR95, 1e-300)) if e > -LR95 else 2.0
        step *= max(1.25, 1.05 * grow)
