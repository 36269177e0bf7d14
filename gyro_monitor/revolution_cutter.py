"""Cutting the gimbal samples into revolutions at the Poincare section (pure: math/numpy).

The section is ``sigma = SECTION_SIGMA`` (half-plane ``k2 = 0, k1 > 0`` of the Earth
frame, crossed with sigma decreasing -- the section :mod:`gyro_sim.theory.exact` uses),
not fixed 2 pi windows: the full model's period is not 2 pi (docs/model.md, "Beyond first
order").  Every estimator of the gyroscope cuts here, on one :class:`SectionFrame`:

* :class:`CrossingCutter` (the estimator's revolutions, :class:`Revolution`): crossing
  times, section values ``mu_n`` and the time integral of rho from cubic interpolants
  through four neighbouring samples, so the per-revolution mean has an O(h^4) error; each
  complete revolution also carries the standard error of its mean (noise scatter and the
  jitter of its two crossings);
* :class:`PhaseCutter` (the data-only prediction's revolutions, :class:`RevolutionSummary`):
  the phase tracked unwrapped (``theta = -sigma``, growing by ~2 pi per revolution);
  boundary ``m`` is declared only once ``theta`` is past ``2 pi m`` by a window, so noise
  jittering about the section cannot make a double crossing, and its time and ``mu`` come
  from least-squares fits over every sample within the window.  Per revolution the
  time-weighted mean of rho uses all its samples (trapezoid in tau); its standard error comes
  from the residual scatter of rho and the jitter of the two boundaries.

The two place a boundary differently (a cubic root through four samples, exact on clean
data; a window fit, robust to noise), so each keeps its own; both share the frame, the
noise scatter (:func:`residual_scatter`) and the mean's weights (:func:`trapezoid_mean`).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Deque, Dict, List, Optional, Protocol, Tuple

import numpy as np

from gyro_sim.model.esg import base_matrix, k_from_alpha, mat_t_vec
from gyro_sim.theory import SECTION_SIGMA

from .interp import cubic_integral, cubic_root, cubic_value

__all__ = ["SectionFrame", "Revolution", "CrossingCutter", "RevolutionSummary", "PhaseCutter", "PhaseWindow",
           "residual_scatter", "trapezoid_mean", "MIN_RETURN_TAU", "MAX_RETURN_TAU", "SE_FLOOR_RAD"]

TWO_PI = 2.0 * math.pi
#: A revolution lasts about 2 pi of tau; returns outside this range mean a
#: missed or spurious crossing (a long gap, noise) and are not used.
MIN_RETURN_TAU, MAX_RETURN_TAU = math.pi, 3.0 * math.pi
#: floor of a revolution mean's standard error, rad (rounding of noise-free data)
SE_FLOOR_RAD = 1e-9


class SectionFrame:
    """Gimbal angles to the spin axis: in the Earth frame, and in the section's frame (the Earth
    frame turned by SECTION_SIGMA about xi3), with the cone angle rho."""

    def __init__(self, base: str, base_rpy_deg: Tuple[float, float, float]):
        self._s = base_matrix(base, tuple(base_rpy_deg))
        self._cs, self._ss = math.cos(SECTION_SIGMA), math.sin(SECTION_SIGMA)

    def axis(self, alpha1: float, alpha2: float) -> Tuple[Tuple[float, float, float], float, float, float]:
        """``(k, k1, k2, rho)``: ``k`` in the Earth frame, ``k1, k2`` in the section's, rho (rad)."""
        k = mat_t_vec(self._s, k_from_alpha(alpha1, alpha2))  # seed 000 eq. (7.4), k_zeta = S k_xi
        k1 = self._cs * k[0] + self._ss * k[1]
        k2 = self._cs * k[1] - self._ss * k[0]
        return k, k1, k2, math.atan2(math.hypot(k1, k2), k[2])  # eq. (2.2)


def residual_scatter(t: np.ndarray, y: np.ndarray) -> float:
    """Standard deviation of the noise on ``y``: each sample against the cubic through its
    two neighbours on either side (uneven spacing allowed), scaled by the variance that
    prediction adds.  Smooth signal leaks in only as h^4 y''''."""
    if len(t) < 5:
        return math.nan
    c = np.arange(2, len(t) - 2)
    nb = np.stack([c - 2, c - 1, c + 1, c + 2], axis=1)
    tn, yn, tc = t[nb], y[nb], t[c]
    w = np.ones_like(tn)
    for j in range(4):
        for k in range(4):
            if j != k:
                w[:, j] *= (tc - tn[:, k]) / (tn[:, j] - tn[:, k])
    e = y[c] - np.sum(w * yn, axis=1)
    gain = 1.0 + np.sum(w * w, axis=1)
    return math.sqrt(float(np.mean(e * e / gain)))


def trapezoid_mean(t: np.ndarray, y: np.ndarray, ta: float, tb: float) -> Tuple[float, np.ndarray, np.ndarray]:
    """Trapezoid mean of y over [ta, tb], ends interpolated: (mean, sample indices, their weights).

    Returned as weights on the samples so that the noise's variance is sigma^2 sum w^2.
    """
    lo = int(np.searchsorted(t, ta, side="right"))  # first sample after ta
    hi = int(np.searchsorted(t, tb, side="left"))  # first sample at or after tb
    idx = np.arange(max(lo - 1, 0), min(hi + 1, len(t)))
    w = np.zeros(len(idx))
    # nodes: ta, t[lo..hi-1], tb
    nodes = np.concatenate([[ta], t[lo:hi], [tb]])
    tw = np.zeros(len(nodes))
    tw[:-1] += 0.5 * np.diff(nodes)
    tw[1:] += 0.5 * np.diff(nodes)
    off = lo - idx[0]
    w[off:off + hi - lo] += tw[1:-1]
    for node_t, weight, left in ((ta, tw[0], lo - 1), (tb, tw[-1], hi - 1)):
        # linear interpolation between samples left and left + 1
        t0, t1 = t[left], t[left + 1]
        lam = (t1 - node_t) / (t1 - t0)
        w[left - idx[0]] += weight * lam
        w[left + 1 - idx[0]] += weight * (1.0 - lam)
    w /= tb - ta
    return float(w @ y[idx]), idx, w


def _boundary_jitter(t: np.ndarray, y: np.ndarray, mean: float, ends: Tuple[Tuple[float, float], ...]) -> float:
    """Variance the boundaries' time jitter adds to a revolution mean: (y_end - mean) dt_end / T per end."""
    duration = ends[1][0] - ends[0][0]
    return sum((float(np.interp(tb, t, y)) - mean) ** 2 * var for tb, var in ends) / duration ** 2


# -- the estimator's cutter ---------------------------------------------------
@dataclass(frozen=True)
class Revolution:
    """One return to the section."""

    index: int
    start_s: float
    end_s: float
    duration_tau: float
    mu_start: float
    mu_end: float
    #: time-weighted mean cone angle over the revolution (None if incomplete)
    mean_rho_deg: Optional[float]
    #: both ends interpolated from contiguous samples and a plausible duration
    returns_ok: bool
    #: no sample missing in between either
    complete: bool
    #: standard error of ``mean_rho_deg`` (noise and crossing jitter; None if incomplete), deg
    mean_rho_se_deg: Optional[float] = None


@dataclass
class _Crossing:
    tau: float
    mu: float
    #: index in the sample buffer of the last sample before the section
    index: int
    exact: bool
    #: the crossing time's variance per unit variance of the noise on k2
    time_gain: float
    #: torques changed during the revolution that ends here: start a new chain
    breaks: bool = False


class CrossingCutter:
    """The estimator's revolutions: fed one sample at a time (tau, rho and the axis in the section
    frame, and whether a hole precedes it), :meth:`add` returns the revolution the sample closed."""

    def __init__(self, samples_per_revolution: int, earth_rate: float):
        self.samples_per_revolution = samples_per_revolution
        self.earth_rate = earth_rate
        #: sample buffer from 3 samples before the last crossing on
        self._tau: List[float] = []
        self._rho: List[float] = []
        self._k1: List[float] = []
        self._k2: List[float] = []
        self._k3: List[float] = []
        self._gap: List[bool] = []
        self._crossing: Optional[_Crossing] = None
        #: revolutions closed so far
        self.revolutions = 0

    def break_chain(self) -> None:
        """The torques changed: the revolution under way straddles the change, its end starts a new chain."""
        if self._crossing is not None:
            self._crossing.breaks = True

    def add(self, tau: float, rho: float, k1: float, k2: float, k3: float, gap: bool) -> Optional[Revolution]:
        """One sample; the revolution it closes (the crossing before the previous sample), if any."""
        self._tau.append(tau)
        self._rho.append(rho)
        self._k1.append(k1)
        self._k2.append(k2)
        self._k3.append(k3)
        self._gap.append(gap)
        if len(self._tau) < 4:
            return None
        return self._check_crossing()

    def _trim(self, start: int) -> None:
        for buf in (self._tau, self._rho, self._k1, self._k2, self._k3, self._gap):
            del buf[:start]
        if self._crossing is not None:
            self._crossing.index -= start

    def _check_crossing(self) -> Optional[Revolution]:
        """Is there a section crossing between the two samples before the newest?

        The newest sample completes the 4-point stencil around that interval.
        """
        n = len(self._tau)
        i = n - 3  # crossing between i and i + 1, stencil i-1 .. i+2
        k2a, k2b = self._k2[i], self._k2[i + 1]
        # sigma decreasing through SECTION_SIGMA: k2 (section frame) from + to -, on the k1 > 0 side
        if not (k2a > 0.0 >= k2b and self._k1[i] > 0.0 and self._k1[i + 1] > 0.0):
            if self._crossing is not None and self._tau[-1] - self._crossing.tau > MAX_RETURN_TAU:
                # no return (the axis stopped winding round Earth's axis, or a long gap): the chain ends
                self._crossing = None
            if self._crossing is None and n > self.samples_per_revolution:
                self._trim(n - 3)  # keep memory bounded while nothing crosses
            return None
        st = slice(i - 1, i + 3)
        ts = self._tau[st]
        if self._crossing is not None and ts[1] - self._crossing.tau < MIN_RETURN_TAU:
            return None  # noise about the section, not a new revolution
        ks = self._k2[st]
        tc = cubic_root(ts, ks)
        mu = max(-1.0, min(1.0, cubic_value(ts, self._k3[st], tc)))
        exact = not any(self._gap[i:i + 3])
        new = _Crossing(tc, mu, i, exact, _time_gain(ts, ks, tc))
        rev = self._revolution(self._crossing, new) if self._crossing is not None else None
        self._crossing = new
        self._trim(i - 1)
        return rev

    def _revolution(self, a: _Crossing, b: _Crossing) -> Revolution:
        """The revolution between two crossings: its mean rho (and that mean's standard error)."""
        duration = b.tau - a.tau
        plausible = a.exact and b.exact and MIN_RETURN_TAU < duration < MAX_RETURN_TAU
        returns_ok = plausible and not a.breaks
        complete = plausible and not any(self._gap[a.index:b.index + 3])
        mean_deg: Optional[float] = None
        se_deg: Optional[float] = None
        if complete:
            tau = np.asarray(self._tau)
            rho = np.asarray(self._rho)
            lo, hi = a.index, b.index
            # stencils m-1..m+2 for the intervals [m, m+1], m = lo..hi
            idx = np.arange(lo, hi + 1)[:, None] + np.arange(-1, 3)[None, :]
            lower = tau[lo:hi + 1].copy()
            upper = tau[lo + 1:hi + 2].copy()
            lower[0] = a.tau
            upper[-1] = b.tau
            integral = float(np.sum(cubic_integral(tau[idx], rho[idx], lower, upper)))
            mean_deg = math.degrees(integral / duration)
            se_deg = math.degrees(self._mean_se(a, b, integral / duration))
        self.revolutions += 1
        t_of = 1.0 / self.earth_rate
        return Revolution(self.revolutions, a.tau * t_of, b.tau * t_of, duration, a.mu, b.mu, mean_deg,
                          returns_ok, complete, se_deg)

    def _mean_se(self, a: _Crossing, b: _Crossing, mean: float) -> float:
        """Standard error of a complete revolution's mean rho, rad: the noise on rho (its residual
        scatter through the weights of the samples, trapezoid weights standing in for the cubics')
        and the jitter of the two crossings (the noise on k2 through each crossing's cubic root)."""
        span = slice(a.index - 1, b.index + 3)
        tau = np.asarray(self._tau[span])
        rho = np.asarray(self._rho[span])
        noise = residual_scatter(tau, rho)
        noise_k2 = residual_scatter(tau, np.asarray(self._k2[span]))
        _, _, w = trapezoid_mean(tau, rho, a.tau, b.tau)
        jitter = _boundary_jitter(tau, rho, mean, ((a.tau, noise_k2 ** 2 * a.time_gain),
                                                   (b.tau, noise_k2 ** 2 * b.time_gain)))
        return max(math.sqrt(noise * noise * float(w @ w) + jitter), SE_FLOOR_RAD)


def _time_gain(ts: List[float], ks: List[float], tc: float) -> float:
    """Variance of a cubic root's time per unit variance of the four values: sum l_j(tc)^2 / slope^2,
    the l_j the Lagrange weights of the four samples at the root."""
    weights = [math.prod((tc - ts[k]) / (ts[j] - ts[k]) for k in range(4) if k != j) for j in range(4)]
    h = 1e-3 * (ts[2] - ts[1])
    slope = (cubic_value(ts, ks, tc + h) - cubic_value(ts, ks, tc - h)) / (2.0 * h)
    return sum(w * w for w in weights) / (slope * slope) if slope != 0.0 else math.inf


# -- the data-only prediction's cutter ------------------------------------------
class PhaseWindow(Protocol):
    """The tuning :class:`PhaseCutter` reads (``gyro_monitor.data_only_cycle.DataOnlyOptions``)."""

    window_rad: float
    min_window_samples: int
    max_gap_samples: float
    max_gap_tau: float
    min_sin_rho: float
    max_revolutions: int
    se_floor_rad: float


@dataclass(frozen=True)
class RevolutionSummary:
    """One revolution between two section crossings (``index`` counts boundaries within a chain)."""

    chain: int
    index: int
    tau_start: float
    tau_end: float
    #: time-weighted mean of rho and its standard error, rad (NaN: incomplete)
    mean_rho: float
    mean_rho_se: float
    #: mu = cos rho at the start crossing and its standard error (NaN: unknown)
    section_mu: float
    section_mu_se: float
    #: residual scatter of the instantaneous rho, rad
    noise_rad: float
    samples: int

    @property
    def complete(self) -> bool:
        return math.isfinite(self.mean_rho)


def _poly_at_zero(x: np.ndarray, y: np.ndarray, degree: int) -> Tuple[float, float]:
    """Least-squares polynomial of ``y`` in ``x``: its value at x = 0 and that value's standard error."""
    a = np.vander(x, degree + 1, increasing=True)
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    dof = len(x) - degree - 1
    res = y - a @ coef
    s2 = float(res @ res) / dof if dof > 0 else math.inf
    cov = np.linalg.pinv(a.T @ a) * s2
    return float(coef[0]), math.sqrt(max(0.0, float(cov[0, 0])))


class _Track:
    """Samples of the revolution under way, from one window before its start crossing."""

    def __init__(self, chain: int):
        self.chain = chain
        self.tau: List[float] = []
        self.theta: List[float] = []
        self.rho: List[float] = []
        self.mu: List[float] = []
        #: next boundary to look for (theta = 2 pi * next_m)
        self.next_m: Optional[int] = None
        #: the last boundary found: index, tau (NaN unknown), its variance, section mu, its se
        self.last: Optional[Tuple[int, float, float, float, float]] = None


class PhaseCutter:
    """The data-only prediction's revolutions (see the module docstring); :meth:`add` takes
    checked samples in time order.  It counts into ``counters`` (``samples_used``,
    ``missing_samples``, ``chain_breaks``, ``near_pole_samples``, ``incomplete_revolutions``,
    ``fit_errors``); memory is bounded by one revolution of samples and ``max_revolutions`` summaries."""

    def __init__(self, frame: SectionFrame, samples_per_revolution: int, options: PhaseWindow,
                 counters: Dict[str, int]):
        self.options = options
        self._frame = frame
        self.dtau = TWO_PI / float(samples_per_revolution)
        self.counters = counters
        #: the last exception a boundary fit raised (counted in ``fit_errors``)
        self.last_error: Optional[str] = None
        #: revolutions closed since the start (resets included)
        self.closed = 0
        self.reset()

    def reset(self) -> None:
        """Forget every revolution (time jumped back, torques changed); the counters stay."""
        self._chain = 0
        self._track = _Track(self._chain)
        self.summaries: Deque[RevolutionSummary] = deque(maxlen=int(self.options.max_revolutions))
        #: the last sample's tau (None: none yet)
        self.last_tau: Optional[float] = None

    @property
    def buffered_samples(self) -> int:
        """Samples held for the revolution under way (one revolution and two windows at most)."""
        return len(self._track.tau)

    def _break_chain(self) -> None:
        self.counters["chain_breaks"] += 1
        self._chain += 1
        self._track = _Track(self._chain)

    def add(self, tau: float, a1: float, a2: float) -> None:
        """One sample later than the last (:attr:`closed` counts the revolutions it closes)."""
        c = self.counters
        k, k1, k2, rho = self._frame.axis(a1, a2)
        sin_rho = math.hypot(k1, k2)
        if sin_rho < self.options.min_sin_rho:
            c["near_pole_samples"] += 1
            return
        c["samples_used"] += 1
        tr = self._track
        if self.last_tau is not None:
            step = tau - self.last_tau
            if step > 1.5 * self.dtau:
                c["missing_samples"] += max(1, int(round(step / self.dtau)) - 1)
            if step > self.options.max_gap_tau:
                self._break_chain()
                tr = self._track
        self.last_tau = tau
        sigma = math.atan2(k2, k1)
        if tr.theta:
            # unwrap about the expected advance (sigma' ~ -1): robust to short holes
            step = tau - tr.tau[-1]
            theta = tr.theta[-1] + step + math.remainder(-sigma - tr.theta[-1] - step, TWO_PI)
        else:
            theta = -sigma
        tr.tau.append(tau)
        tr.theta.append(theta)
        tr.rho.append(rho)
        tr.mu.append(k[2])
        w = self.options.window_rad
        if tr.next_m is None:
            tr.next_m = math.ceil((theta + w) / TWO_PI)  # first boundary whose window is whole
        if theta > TWO_PI * tr.next_m + w:
            try:
                self._boundary()
            except Exception as exc:  # noqa: BLE001 - a monitor counts a failed fit, it does not die of it
                c["fit_errors"] += 1
                self.last_error = f"{type(exc).__name__}: {exc}"
                self._break_chain()
        elif tau - tr.tau[0] > 2.0 * TWO_PI:
            # the buffer starts one window before the last boundary: no return for a
            # revolution and more, the axis stopped winding round Earth's axis
            self._break_chain()

    def _boundary(self) -> None:
        """Boundary ``next_m`` is behind us with its whole window: fit it, close the revolution."""
        o = self.options
        tr = self._track
        m = tr.next_m
        assert m is not None
        tau = np.asarray(tr.tau)
        theta = np.asarray(tr.theta) - TWO_PI * m
        sel = np.abs(theta) <= o.window_rad
        t_b, var_b, mu_b, mu_se = math.nan, math.nan, math.nan, math.nan
        if int(sel.sum()) >= o.min_window_samples:
            # tau and mu as smooth functions of the phase, read at the section
            t_b, se_t = _poly_at_zero(theta[sel], tau[sel], 2)
            var_b = se_t * se_t
            mu_b, mu_se = _poly_at_zero(theta[sel], np.asarray(tr.mu)[sel], 2)
        if tr.last is not None:
            m_a, t_a, var_a, mu_a, mu_a_se = tr.last
            self._close(tr, m_a, t_a, var_a, mu_a, mu_a_se, t_b, var_b)
        tr.last = (m, t_b, var_b, mu_b, mu_se)
        tr.next_m = m + 1
        # keep from one window before this boundary
        keep = int(np.argmax(theta > -o.window_rad - 0.05))
        if keep > 0:
            for buf in (tr.tau, tr.theta, tr.rho, tr.mu):
                del buf[:keep]

    def _close(self, tr: _Track, m: int, t_a: float, var_a: float, mu_a: float, mu_a_se: float,
               t_b: float, var_b: float) -> None:
        o = self.options
        tau = np.asarray(tr.tau)
        rho = np.asarray(tr.rho)
        mean, se, noise, n = math.nan, math.nan, math.nan, 0
        if math.isfinite(t_a) and math.isfinite(t_b) and t_b > t_a and tau[0] < t_a and tau[-1] > t_b:
            inside = (tau >= t_a) & (tau <= t_b)
            n = int(inside.sum())
            lo = max(int(np.argmax(inside)) - 1, 0)
            hi = min(lo + n + 2, len(tau))
            span = tau[lo:hi]
            if n >= 5 and float(np.max(np.diff(span))) <= (o.max_gap_samples + 0.5) * self.dtau:
                mean, idx, w = trapezoid_mean(tau, rho, t_a, t_b)
                noise = residual_scatter(span, rho[lo:hi])
                jitter = _boundary_jitter(tau, rho, mean, ((t_a, var_a), (t_b, var_b)))
                var = noise * noise * float(w @ w) + jitter
                se = max(math.sqrt(var), o.se_floor_rad)
        if not math.isfinite(mean):
            self.counters["incomplete_revolutions"] += 1
        self.summaries.append(RevolutionSummary(tr.chain, m, t_a, t_b, mean, se, mu_a, mu_a_se, noise, n))
        self.closed += 1
