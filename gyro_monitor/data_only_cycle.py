"""Data-only (model-free) prediction of the limit cycle from noisy gimbal angles (pure: numpy/scipy).

No torque, no model: the cycle is read off the sequence of revolutions.

* **Revolutions** come from :class:`~gyro_monitor.revolution_cutter.PhaseCutter`: boundaries
  where the unwrapped phase passes the Poincare section, placed by window fits robust to noise,
  and per revolution the time-weighted mean of rho with its standard error.
* **Across revolutions**: the revolution means ``R_n = M(mu_n)`` are a smooth
  function of the state at the section, so they obey a one-dimensional map
  ``R_{n+1} = P(R_n)`` conjugate to the section's return map: its fixed point
  is the cycle's mean rho and its slope there the cycle's multiplier q
  (conjugation keeps the derivative at a fixed point).  ``P`` is a polynomial
  in ``R - R_ref`` fitted by generalised least squares with the errors in both
  variables (effective variance: the residual of a pair carries the noise of
  both means, and consecutive pairs share one).  Far from the cycle the map is
  curved (moscow_stable from 60 deg: its local slope grows from 0.63 to 0.77
  over ten revolutions), so the degree and the window of recent revolutions
  are chosen by the data: the largest window in which some degree has a
  chi-square consistent with the per-revolution errors, and the answer from
  one degree more than the lowest such, so that a curvature too small to see
  in the residuals still shows in the interval of an extrapolation.
* The answer carries 95% intervals (delta method through the fixed point
  ``P(u*) = u*``, ``q = P'(u*)``) and says ``not_enough_data`` instead of a
  number when too few revolutions, an unresolved q or a too wide interval
  would make that number meaningless.

:class:`DataOnlyPredictor` is the incremental form (``add`` per sample,
O(1) amortised; memory bounded by one revolution of samples and
:attr:`DataOnlyOptions.max_revolutions` summaries);
:func:`summarize_revolutions` and :func:`fit_cycle` are the pure pieces over
arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
from scipy.linalg import solveh_banded
from scipy.special import chdtrc  # chi2.sf itself; scipy.stats would be half a second of a start

from gyro_sim.theory import rho_deg_of_mu

from .revolution_cutter import PhaseCutter, RevolutionSummary, SectionFrame
from .sample_check import DUPLICATE, INVALID, OUT_OF_ORDER, BadSample, read_sample, stamp_order
from .verdict import Z95

__all__ = [
    "DataOnlyOptions",
    "DataOnlyPrediction",
    "DataOnlyPredictor",
    "RevolutionSummary",
    "COUNTERS",
    "STATUS_OK",
    "STATUS_NOT_ENOUGH_DATA",
    "fit_cycle",
    "summarize_revolutions",
    "predict_from_samples",
]

STATUS_OK = "ok"
STATUS_NOT_ENOUGH_DATA = "not_enough_data"

COUNTERS = ("samples_received", "samples_used", "nan_samples", "invalid_samples", "out_of_order_samples",
            "missing_samples", "chain_breaks", "near_pole_samples", "incomplete_revolutions", "fit_errors")


@dataclass(frozen=True)
class DataOnlyOptions:
    """Tuning of the data-only prediction (defaults suit the simulator's 360 samples per revolution)."""

    #: half-width in phase of the window fitted at each section crossing, rad
    window_rad: float = 0.35
    #: fewer samples than this in a crossing window: boundary unknown
    min_window_samples: int = 8
    #: a revolution with a hole longer than this many sample periods has no mean
    max_gap_samples: float = 8.0
    #: a hole longer than this (tau) loses the phase: the chain of revolutions restarts.
    #: Shorter ones are bridged by the expected advance of the phase (sigma' ~ -1, off by
    #: O(epsilon) ripple and 0.2% drift): the revolutions they touch have no mean, and
    #: the map is fitted across them
    max_gap_tau: float = 2.0
    #: below this cone angle (sin rho) the phase is noise: samples are not used
    min_sin_rho: float = 0.02
    #: revolution summaries kept (the fit's longest window)
    max_revolutions: int = 400
    #: fewest revolution means before any prediction
    min_revolutions: int = 6
    #: highest degree of the map polynomial
    max_degree: int = 4
    #: a model is consistent with the errors when its chi-square p-value is above this
    chi2_alpha: float = 0.001
    #: not_enough_data when the multiplier's 95% half-width is wider than this
    max_multiplier_halfwidth: float = 0.1
    #: not_enough_data when the cycle's mean rho 95% half-width is wider than this, degrees
    max_mean_halfwidth_deg: float = 0.5
    #: not_enough_data when the means used spread less than this many standard errors
    min_signal_to_noise: float = 10.0
    #: floor of a revolution mean's standard error, rad (rounding of noise-free data)
    se_floor_rad: float = 1e-9

    @classmethod
    def of(cls, options: Union[None, "DataOnlyOptions", Mapping[str, Any]]) -> "DataOnlyOptions":
        """Options from a mapping (unknown names ignored: the monitor's table holds more)."""
        if options is None:
            return cls()
        if isinstance(options, DataOnlyOptions):
            return options
        # each value converted to its field's type: a bad one fails here, naming itself
        types = {f.name: type(getattr(cls(), f.name)) for f in fields(cls)}
        return replace(cls(), **{k: types[k](v) for k, v in options.items() if k in types})


@dataclass(frozen=True)
class DataOnlyPrediction:
    """The cycle read off the revolutions, or why there is none."""

    status: str
    message: str
    multiplier: Optional[float] = None
    multiplier_ci95: Optional[Tuple[float, float]] = None
    section_mu: Optional[float] = None
    section_mu_ci95: Optional[Tuple[float, float]] = None
    mean_rho_deg: Optional[float] = None
    mean_rho_ci95_deg: Optional[Tuple[float, float]] = None
    #: pairs of consecutive revolution means the map was fitted to
    returns: int = 0
    #: revolution means in the fitted window
    revolutions_used: int = 0
    #: degree of the fitted map polynomial
    degree: Optional[int] = None
    #: median residual scatter of the instantaneous rho, rad
    noise_rad: Optional[float] = None
    #: chi-square per degree of freedom of the chosen fit
    reduced_chi2: Optional[float] = None

    @property
    def ok(self) -> bool:
        return self.status == STATUS_OK

    @property
    def section_rho_deg(self) -> Optional[float]:
        return rho_deg_of_mu(self.section_mu)

    def to_json(self) -> Dict[str, Any]:
        return {
            "status": self.status,
            "message": self.message,
            "multiplier": self.multiplier,
            "multiplier_ci95": None if self.multiplier_ci95 is None else list(self.multiplier_ci95),
            "section_mu": self.section_mu,
            "section_rho_deg": self.section_rho_deg,
            "mean_rho_deg": self.mean_rho_deg,
            "mean_rho_ci95_deg": None if self.mean_rho_ci95_deg is None else list(self.mean_rho_ci95_deg),
            "returns": self.returns,
            "revolutions_used": self.revolutions_used,
            "degree": self.degree,
            "noise_rad": self.noise_rad,
        }


class DataOnlyPredictor:
    """Incremental data-only prediction; see the module docstring.

    ``values`` is the simulator's full parameter set (``base``, ``base_rpy_deg``,
    ``samples_per_revolution``); ``add`` takes tau (= earth_rate * t) and the
    gimbal angles in rad and never raises on bad data (it counts it).  Out-of-order
    stamps are dropped; a restart (time jumping back) or a torque change is the
    caller's to recognise, with :meth:`reset`: the map changes with the torques.
    """

    def __init__(self, values: Mapping[str, Any], options: Union[None, DataOnlyOptions, Mapping[str, Any]] = None):
        self.options = DataOnlyOptions.of(options)
        frame = SectionFrame(values["base"], tuple(values.get("base_rpy_deg", (0.0, 0.0, 0.0))))
        self.counters: Dict[str, int] = {name: 0 for name in COUNTERS}
        self._cutter = PhaseCutter(frame, int(values["samples_per_revolution"]), self.options, self.counters)
        self._cached: Optional[DataOnlyPrediction] = None

    @property
    def last_error(self) -> Optional[str]:
        """The last exception a boundary fit raised (counted in ``fit_errors``)."""
        return self._cutter.last_error

    def reset(self) -> None:
        """Forget everything but the counters (time jumped back, torques changed)."""
        self._cutter.reset()
        self._cached = None

    @property
    def revolutions(self) -> Tuple[RevolutionSummary, ...]:
        return tuple(self._cutter.summaries)

    @property
    def buffered_samples(self) -> int:
        """Samples held for the revolution under way (the memory that grows with a revolution)."""
        return self._cutter.buffered_samples

    def add(self, tau: float, alpha1: float, alpha2: float) -> None:
        c = self.counters
        c["samples_received"] += 1
        try:
            tau, a1, a2 = read_sample(tau, (alpha1, alpha2), stamp_ns=False)
        except BadSample as bad:
            c["invalid_samples" if bad.reason == INVALID else "nan_samples"] += 1
            return
        if stamp_order(self._cutter.last_tau, tau, math.inf) in (DUPLICATE, OUT_OF_ORDER):
            c["out_of_order_samples"] += 1
            return
        closed = self._cutter.closed
        self._cutter.add(tau, a1, a2)
        if self._cutter.closed != closed:
            self._cached = None

    def prediction(self) -> DataOnlyPrediction:
        """The fit over the latest chain of revolutions (cached until a revolution closes)."""
        if self._cached is None:
            self._cached = fit_cycle(self._cutter.summaries, self.options)
        return self._cached


def summarize_revolutions(values: Mapping[str, Any], tau: Sequence[float], alpha1: Sequence[float],
                          alpha2: Sequence[float],
                          options: Union[None, DataOnlyOptions, Mapping[str, Any]] = None
                          ) -> Tuple[Tuple[RevolutionSummary, ...], Dict[str, int]]:
    """Revolution summaries of a whole record (the incremental path, fed in one go) and the counters."""
    p = DataOnlyPredictor(values, options)
    for t, a1, a2 in zip(tau, alpha1, alpha2):
        p.add(t, a1, a2)
    return p.revolutions, dict(p.counters)


def predict_from_samples(values: Mapping[str, Any], tau: Sequence[float], alpha1: Sequence[float],
                         alpha2: Sequence[float],
                         options: Union[None, DataOnlyOptions, Mapping[str, Any]] = None) -> DataOnlyPrediction:
    """:func:`fit_cycle` of :func:`summarize_revolutions`."""
    revs, _ = summarize_revolutions(values, tau, alpha1, alpha2, options)
    return fit_cycle(revs, options)


# -- across revolutions ------------------------------------------------------
@dataclass(frozen=True)
class _MapFit:
    degree: int
    #: P(u) = sum coef[j] u^j, u = R - ref
    coef: np.ndarray
    cov: np.ndarray
    ref: float
    chi2: float
    dof: int
    pairs: int
    used: int
    #: fixed point (rad), multiplier and their standard errors (None: no fixed point)
    star: Optional[float]
    star_se: float
    q: float
    q_se: float

    @property
    def p_value(self) -> float:
        return float(chdtrc(self.dof, self.chi2)) if self.dof > 0 else 0.0


def _latest_chain(revs: Sequence[RevolutionSummary]) -> List[RevolutionSummary]:
    if not revs:
        return []
    chain = revs[-1].chain
    out = [r for r in revs if r.chain == chain]
    return out


def _fit_map(index: np.ndarray, y: np.ndarray, se: np.ndarray, degree: int) -> Optional[_MapFit]:
    """Effective-variance GLS of ``y[n+1] = P(y[n])`` over the consecutive pairs of ``index``.

    The residual ``r_n = y_{n+1} - P(y_n)`` carries ``e_{n+1} - P'(y_n) e_n``:
    variance ``se_{n+1}^2 + P'^2 se_n^2``, and ``-P'(y_{n+1}) se_{n+1}^2``
    shared with the next pair.  P' comes from the previous pass (three passes
    from an ordinary fit settle it to far below its standard error).
    """
    pair = np.nonzero(np.diff(index) == 1)[0]
    n_pairs = len(pair)
    npar = degree + 1
    if n_pairs - npar < 2:
        return None
    ref = float(y[-1])  # polynomial in the offset from the newest mean: well conditioned
    scale = float(np.ptp(y)) or 1.0
    x = (y[pair] - ref) / scale
    z = (y[pair + 1] - ref) / scale
    sx, sz = se[pair] / scale, se[pair + 1] / scale
    a = np.vander(x, npar, increasing=True)
    coef = np.linalg.lstsq(a / sz[:, None], z / sz, rcond=None)[0]
    chained = np.zeros(n_pairs, dtype=bool)
    chained[1:] = pair[1:] == pair[:-1] + 1  # pair j starts where pair j-1 ends
    for _ in range(3):
        slope = np.polynomial.polynomial.polyval(x, np.polynomial.polynomial.polyder(coef))
        diag = sz * sz + slope * slope * sx * sx
        off = np.zeros(n_pairs)
        # cov(r_{j-1}, r_j) = -P'(x_j) se(x_j)^2 when pair j starts at the end of pair j-1
        off[1:] = np.where(chained[1:], -slope[1:] * sx[1:] ** 2, 0.0)
        band = np.vstack([off, diag])  # upper form for solveh_banded
        try:
            ca = solveh_banded(band, a)
            cz = solveh_banded(band, z)
        except (np.linalg.LinAlgError, ValueError):
            return None
        info = a.T @ ca
        try:
            coef = np.linalg.solve(info, a.T @ cz)
            cov = np.linalg.inv(info)
        except np.linalg.LinAlgError:
            return None
    res = z - a @ coef
    chi = float(res @ solveh_banded(band, res))
    dof = n_pairs - npar
    # fixed point: P(u) - u = 0, the real root nearest the data's end (where the chain is heading)
    g = coef.copy()
    g[1] -= 1.0
    roots = np.roots(g[::-1]) if np.any(g[1:] != 0.0) else np.array([])
    roots = roots[np.abs(np.imag(roots)) < 1e-9].real if len(roots) else roots
    star = None
    star_se = q = q_se = math.nan
    if len(roots):
        u = float(roots[np.argmin(np.abs(roots))])  # u = 0 is the newest mean
        d1 = np.polynomial.polynomial.polyder(coef)
        d2 = np.polynomial.polynomial.polyder(coef, 2)
        q = float(np.polynomial.polynomial.polyval(u, d1))
        curv = float(np.polynomial.polynomial.polyval(u, d2)) if len(d2) else 0.0
        if abs(q - 1.0) > 1e-12:
            powers = u ** np.arange(npar)
            du = -powers / (q - 1.0)  # implicit differentiation of P(u*) - u* = 0
            dq = np.arange(npar) * np.concatenate([[0.0], u ** np.arange(npar - 1)]) + curv * du
            star = ref + scale * u
            star_se = scale * math.sqrt(max(0.0, float(du @ cov @ du)))
            q_se = math.sqrt(max(0.0, float(dq @ cov @ dq)))
    return _MapFit(degree, coef, cov, ref, chi, dof, n_pairs, len(y), star, star_se, q, q_se)


def _inflate(fit: _MapFit) -> _MapFit:
    """Scale the errors by the Birge ratio when the residuals exceed the stated errors."""
    ratio = fit.chi2 / fit.dof if fit.dof > 0 else math.inf
    if ratio <= 1.0 or not math.isfinite(ratio):
        return fit
    f = math.sqrt(ratio)
    return replace(fit, star_se=fit.star_se * f, q_se=fit.q_se * f, cov=fit.cov * ratio)


def _choose(index: np.ndarray, y: np.ndarray, se: np.ndarray, o: DataOnlyOptions) -> Tuple[Optional[_MapFit], str]:
    """The largest window of recent revolutions whose map the data can pin down.

    In each window (all, then 2/3 of it, ...) the lowest degree whose
    chi-square is consistent with the errors is what the data visibly needs;
    the answer is taken from one degree more.  A curvature the chi-square
    cannot see can still move an
    extrapolation far from the data (noise-free moscow_realistic, 6 means
    from 60 deg: a straight map puts the cycle 4.8 deg off, a quadratic
    1.1 deg, each with an error of 1e-3 deg or less); the extra term puts
    that into the interval instead of into a confident wrong number.  A
    window too short for that check gives no answer.  When no window passes
    (noise-free data: the errors are rounding, the misfit is the polynomial's),
    the fit with the least chi-square per degree of freedom is taken, its
    errors scaled by the Birge ratio.
    """
    sizes: List[int] = []
    k = len(y)
    while k >= o.min_revolutions:  # geometric: O(n) work over all windows
        sizes.append(k)
        k = int(k * 2 / 3)
    reason = "too few revolutions to fit the map and check its curvature"
    fallback: Optional[_MapFit] = None
    for k in sizes:
        fits: Dict[int, Optional[_MapFit]] = {}

        def get(d: int) -> Optional[_MapFit]:
            if d not in fits:
                f = _fit_map(index[-k:], y[-k:], se[-k:], d)
                fits[d] = None if f is None or f.star is None else _inflate(f)
            return fits[d]

        tried = [f for f in (get(d) for d in range(1, o.max_degree)) if f is not None]
        if not tried:
            continue
        passing = [f for f in tried if f.p_value >= o.chi2_alpha]
        base = passing[0] if passing else min(tried, key=lambda f: f.chi2 / f.dof)
        chosen = get(base.degree + 1)
        if chosen is None:
            pairs = int(np.sum(np.diff(index[-k:]) == 1))
            if pairs < base.degree + 4:
                reason = (f"{pairs} returns are too few to check the map's curvature "
                          f"(degree {base.degree + 1} needs {base.degree + 4})")
            else:
                reason = f"the map of degree {base.degree + 1} has no fixed point near the data"
            continue
        if passing:
            return chosen, ""
        if fallback is None or chosen.chi2 / chosen.dof < fallback.chi2 / fallback.dof:
            fallback = chosen
    return fallback, reason


def fit_cycle(revolutions: Sequence[RevolutionSummary],
              options: Union[None, DataOnlyOptions, Mapping[str, Any]] = None) -> DataOnlyPrediction:
    """The cycle from the latest chain of revolution summaries; never raises."""
    o = DataOnlyOptions.of(options)
    chain = _latest_chain(list(revolutions))
    complete = [r for r in chain if r.complete]
    noise = float(np.median([r.noise_rad for r in complete])) if complete else None
    base = {"revolutions_used": len(complete), "noise_rad": noise}
    if len(complete) < o.min_revolutions:
        return DataOnlyPrediction(STATUS_NOT_ENOUGH_DATA,
                                  f"not enough data: {len(complete)} complete revolutions, "
                                  f"{o.min_revolutions} needed", **base)
    index = np.array([r.index for r in complete])
    y = np.array([r.mean_rho for r in complete])
    se = np.array([r.mean_rho_se for r in complete])
    try:
        fit, reason = _choose(index, y, se, o)
    except Exception as exc:  # noqa: BLE001 - a monitor reports a failed fit, it does not die of it
        fit, reason = None, f"fit failed: {type(exc).__name__}: {exc}"
    if fit is None or fit.star is None:
        return DataOnlyPrediction(STATUS_NOT_ENOUGH_DATA, f"not enough data: {reason}", **base)
    used = fit.used
    window = y[-used:]
    spread = float(np.ptp(window)) / float(np.median(se[-used:]))
    q_ci = (fit.q - Z95 * fit.q_se, fit.q + Z95 * fit.q_se)
    star_deg, star_hw = math.degrees(fit.star), math.degrees(Z95 * fit.star_se)
    mean_ci = (star_deg - star_hw, star_deg + star_hw)
    common = dict(multiplier=fit.q, multiplier_ci95=q_ci, mean_rho_deg=star_deg, mean_rho_ci95_deg=mean_ci,
                  returns=fit.pairs, revolutions_used=used, degree=fit.degree, noise_rad=noise,
                  reduced_chi2=fit.chi2 / fit.dof)
    problem = None
    if spread < o.min_signal_to_noise:
        problem = (f"signal below noise: the {used} means spread {spread:.1f} standard errors "
                   f"(< {o.min_signal_to_noise:g})")
    elif not math.isfinite(fit.q_se) or Z95 * fit.q_se > o.max_multiplier_halfwidth:
        problem = f"multiplier not resolved: {fit.q:.3f} +- {Z95 * fit.q_se:.3f} (95%)"
    elif not math.isfinite(star_hw) or star_hw > o.max_mean_halfwidth_deg:
        problem = f"cycle not resolved: mean rho {star_deg:.3f} +- {star_hw:.3f} deg (95%)"
    if problem is not None:
        return DataOnlyPrediction(STATUS_NOT_ENOUGH_DATA, f"not enough data: {problem}",
                                  returns=fit.pairs, revolutions_used=used, degree=fit.degree, noise_rad=noise)
    section, section_ci = _section_at_cycle(chain, fit)
    return DataOnlyPrediction(
        STATUS_OK,
        f"data-only cycle: mean rho {star_deg:.4f} +- {star_hw:.4f} deg, multiplier {fit.q:.4f} "
        f"+- {Z95 * fit.q_se:.4f} (95%; degree {fit.degree}, {used} revolutions)",
        section_mu=section, section_mu_ci95=section_ci, **common)


def _section_at_cycle(chain: Sequence[RevolutionSummary], fit: _MapFit
                      ) -> Tuple[Optional[float], Optional[Tuple[float, float]]]:
    """The section value at the cycle: mu at the start of a revolution is a smooth function
    of that revolution's mean (the same conjugation), fitted and read at the fixed point."""
    rows = [r for r in chain[-fit.used:] if r.complete and math.isfinite(r.section_mu)
            and math.isfinite(r.section_mu_se) and r.section_mu_se > 0.0]
    degree = min(fit.degree, len(rows) - 3)
    if degree < 1 or fit.star is None:
        return None, None
    x = np.array([r.mean_rho for r in rows]) - fit.star
    s = np.array([r.section_mu for r in rows])
    w = 1.0 / np.array([r.section_mu_se for r in rows])
    scale = float(np.ptp(x)) or 1.0
    a = np.vander(x / scale, degree + 1, increasing=True)
    coef, *_ = np.linalg.lstsq(a * w[:, None], s * w, rcond=None)
    res = (s - a @ coef) * w
    dof = len(rows) - degree - 1
    ratio = max(1.0, float(res @ res) / dof)
    cov = np.linalg.inv((a * w[:, None]).T @ (a * w[:, None])) * ratio
    slope = float(coef[1]) / scale
    sd = math.sqrt(max(0.0, float(cov[0, 0]) + slope * slope * fit.star_se ** 2))
    mu = float(coef[0])
    return mu, (mu - Z95 * sd, mu + Z95 * sd)
