"""The monitor's estimator for seed 000's gyroscope (pure: math/numpy/scipy, no rclpy).

Fed one gimbal sample ``(alpha1, alpha2)`` at a time with its sim-time stamp,
it keeps

* the instantaneous cone angle: ``k_zeta`` from eq. (7.4), ``k_xi = S^T k_zeta``,
  ``rho`` from (2.2);
* revolutions cut at the Poincare section ``sigma = SECTION_SIGMA`` (half-plane
  ``k2 = 0, k1 > 0`` of the Earth frame, crossed with sigma decreasing -- the
  section :mod:`gyro_sim.theory.exact` uses), not at fixed 2 pi windows: the
  full model's period is not 2 pi (docs/model.md, "Beyond first order").  Crossing times,
  section values ``mu_n`` and the time integral of rho are taken from cubic
  interpolants through four neighbouring samples, so the per-revolution mean
  has an O(h^4) error;
* a data-only prediction: ``mu_{n+1} - mu* = q (mu_n - mu*)`` fitted to the
  last section returns, with the revolution means extrapolated by the same q;
* an identification of the drift model: least squares of the per-revolution
  change of mu against the first-order rate f(mu) of eqs. (5.1)/(7.7);
* near the pole on a polar base, the spiral of section 8, eq. (8.2):
  ``z_{n+1} = q z_n + d`` on ``z = alpha1 + i alpha2``;
* a verdict from a small state machine (:class:`~gyro_monitor.verdict.Verdict`).

Predictions from the known parameters come from one function, :func:`predict`
(the theory modules), which tests may replace.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Deque, Dict, List, Mapping, Optional, Tuple

import numpy as np

from gyro_sim.model.esg import TORQUE_NAMES, base_matrix, k_from_alpha, mat_t_vec
from gyro_sim.model.stepper import sample_period_s
from gyro_sim.params import SIM_PARAMS, resolve
from gyro_sim.theory import SECTION_SIGMA, ExactCycle, FirstOrderCycle, rho_deg_of_mu

from .background import make_fitter
from .cycle_fit import FittedCycle, eta_revolutions
from .data_only import DataOnlyPrediction, DataOnlyPredictor
from .fits import Identification, LeastSquares, SpiralFit, fit_spiral, identify_drift_rows
from .interp import cubic_integral, cubic_root, cubic_value
from .params import resolve_options
from .predictions import Predictor, predict
from .verdict import ERROR, OK, WARN, Z95, MarkerCycle, Value, Verdict

__all__ = ["EsgEstimator", "Revolution", "COUNTERS"]

TWO_PI = 2.0 * math.pi
#: Parameters whose change makes the run a different one: reset.
_STRUCTURE = ("model", "latitude_deg", "base", "base_rpy_deg", "earth_rate", "samples_per_revolution")
#: A revolution lasts about 2 pi of tau; returns outside this range mean a
#: missed or spurious crossing (a long gap, noise) and are not used.
_MIN_RETURN_TAU, _MAX_RETURN_TAU = math.pi, 3.0 * math.pi
_SIM_NAMES = frozenset(s.name for s in SIM_PARAMS)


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


@dataclass
class _Crossing:
    tau: float
    mu: float
    #: index in the sample buffer of the last sample before the section
    index: int
    exact: bool
    #: torques changed during the revolution that ends here: start a new chain
    breaks: bool = False


#: How exactly two computations of one cycle's mean rho agree (the fit's integrator and the
#: return-map search each keep ~1e-9 deg): a fitted interval narrower than this (noise-free
#: data) says nothing against the nominal cycle.
CYCLE_ACCURACY_DEG = 1e-5


@dataclass(frozen=True)
class Judgement:
    """One revolution's mean against the cycle it is judged by."""

    #: the cycle's mean rho (nominal torques' exact cycle, or the fitted one), deg
    cycle_deg: float
    #: that cycle's own 95% half-width (0 for the nominal one), deg
    cycle_halfwidth_deg: float
    #: ``nominal`` or ``fitted``
    source: str
    #: |mean - cycle|, deg
    distance_deg: float
    #: 95% uncertainty of that distance, deg
    u_deg: float
    #: the part of it that is the revolution mean's own noise (more revolutions do not shrink it), deg
    noise_u_deg: float
    #: ``inside``, ``outside`` or ``undecided`` (the tolerance lies within the uncertainty)
    verdict: str


COUNTERS = ("samples_received", "samples_used", "nan_samples", "invalid_samples", "duplicate_stamps",
            "out_of_order_stamps", "gaps", "missing_samples", "incomplete_revolutions", "resets",
            "gimbal_lock_samples")


@dataclass
class _Run:
    """Everything that a reset (time jumping back) starts afresh."""

    last_ns: Optional[int] = None
    # sample buffer from 3 samples before the last crossing on
    tau: List[float] = field(default_factory=list)
    rho: List[float] = field(default_factory=list)
    k1: List[float] = field(default_factory=list)
    k2: List[float] = field(default_factory=list)
    k3: List[float] = field(default_factory=list)
    gap: List[bool] = field(default_factory=list)
    crossing: Optional[_Crossing] = None
    revolutions: int = 0
    history: Deque[Revolution] = field(default_factory=lambda: deque(maxlen=1000))
    # section values of the current chain (consecutive, plausible returns)
    chain: List[float] = field(default_factory=list)
    # complete revolutions of the chain: start section value and mean rho
    means: List[float] = field(default_factory=list)
    mean_starts: List[float] = field(default_factory=list)
    last_mean_deg: Optional[float] = None
    last_section_mu: Optional[float] = None
    last_duration_tau: Optional[float] = None
    hold: int = 0
    state: str = "WAITING"
    locked: bool = False
    lock_t_s: Optional[float] = None
    #: the data-only (model-free) prediction, fed every sample, and its latest answer
    data_only_predictor: Any = None
    data_only: Optional[DataOnlyPrediction] = None
    #: the fitted cycle's latest answer
    fitted: Optional[FittedCycle] = None
    #: revolutions in a row whose mean could not be told inside or outside the tolerance
    undecided: int = 0
    #: the latest comparison of a revolution's mean with the cycle it is judged against
    judged: Optional["Judgement"] = None
    ident: Optional[LeastSquares] = None
    identification: Optional[Identification] = None
    # polar regime: recent gimbal samples
    polar_a1: Deque[float] = field(default_factory=deque)
    polar_a2: Deque[float] = field(default_factory=deque)
    polar_gap: Deque[bool] = field(default_factory=deque)
    polar_since_fit: int = 0
    spiral: Optional[SpiralFit] = None
    polar: bool = False
    rho_last: Optional[float] = None
    start: Optional[Tuple[float, float]] = None
    k_last: Optional[Tuple[float, float, float]] = None


class EsgEstimator:
    """The monitor's estimator for seed 000's gyroscope; see the module docstring.

    ``values`` is the simulator's full parameter set (as :func:`gyro_sim.params.resolve`
    returns it), ``options`` the monitor's (:data:`gyro_monitor.params.MONITOR_PARAMS`);
    ``predictor`` replaces :func:`predict` (tests hand in reference numbers).
    """

    def __init__(self, values: Mapping[str, Any], options: Optional[Mapping[str, Any]] = None,
                 predictor: Optional[Predictor] = None, background_ok: bool = False):
        """``background_ok``: the fitted cycle may be refitted in a worker process
        (option ``fit_mode: auto``; a live node says so, offline analysis does not)."""
        self.options = resolve_options(options or {})
        self._predictor: Predictor = predictor or predict
        self._background_ok = background_ok
        self._fitter: Any = None
        self.counters: Dict[str, int] = {name: 0 for name in COUNTERS}
        self.last_reset: Optional[str] = None
        self._configure(values)
        self._run = _Run()
        self._new_chain()

    # -- configuration ----------------------------------------------------
    def _configure(self, values: Mapping[str, Any]) -> None:
        known = {k: v for k, v in values.items() if k in _SIM_NAMES}
        self.values: Dict[str, Any] = resolve(known)
        if self.values["model"] != "esg":
            raise ValueError(f"EsgEstimator needs model esg, got {self.values['model']!r}")
        self._s = base_matrix(self.values["base"], self.values["base_rpy_deg"])
        self.earth_rate = float(self.values["earth_rate"])
        self.dt_s = sample_period_s(self.values)
        self.dt_ns = self.dt_s * 1e9
        self.dtau = self.dt_s * self.earth_rate
        self.samples_per_revolution = int(self.values["samples_per_revolution"])
        self._lock_cos = math.sin(math.radians(self.options["gimbal_lock_margin_deg"]))
        self._cs, self._ss = math.cos(SECTION_SIGMA), math.sin(SECTION_SIGMA)
        self.predictions = self._predictor(self.values, exact=True)
        self._hole_ns = (int(self.options["max_hole_samples"]) + 1.5) * self.dt_ns
        cycles, source = self._cycles()
        #: the theory says there is no cycle at all (then NO_CYCLE needs no full revolution)
        self._no_cycle = source is not None and not cycles

    def set_options(self, options: Mapping[str, Any]) -> None:
        """New monitor parameters (tolerance, hold, margins); take effect from the next sample."""
        merged = dict(self.options)
        merged.update(options)
        old = self.options
        self.options = resolve_options(merged)
        self._lock_cos = math.sin(math.radians(self.options["gimbal_lock_margin_deg"]))
        self._hole_ns = (int(self.options["max_hole_samples"]) + 1.5) * self.dt_ns
        if any(old[k] != self.options[k] for k in ("fit_mode", "fit_window_revolutions")):
            self._new_fitter()

    def set_values(self, values: Mapping[str, Any]) -> None:
        """New simulator parameters (e.g. torques changed mid-run: /gyro/config again).

        Torque changes recompute the predictions and restart the fits and the
        convergence count from the next section crossing; a change of frame,
        latitude, rate or sampling is a different run and resets everything.
        """
        merged = dict(self.values)
        merged.update({k: v for k, v in values.items() if k in _SIM_NAMES})
        merged = resolve(merged)
        if any(merged[k] != self.values[k] for k in _STRUCTURE):
            self._configure(merged)
            self._reset("configuration changed (" + ", ".join(k for k in _STRUCTURE if merged[k] != self.values[k])
                        + ")")
            return
        if all(merged[k] == self.values[k] for k in TORQUE_NAMES):
            self.values = merged
            return
        self._configure(merged)
        self._new_chain()
        run = self._run
        run.hold = 0
        if run.state == "CONVERGED":
            run.state = "CONVERGING"

    def _new_chain(self) -> None:
        """Start the section-return fits afresh (start, reset, torques changed)."""
        run = self._run
        run.chain = []
        run.means, run.mean_starts = [], []
        run.data_only = None
        run.data_only_predictor = DataOnlyPredictor(self.values, self.options)
        run.fitted = None
        self._new_fitter()
        base = self.values["base"]
        n = {"polar": 2, "equatorial": 3}.get(base)
        run.ident = LeastSquares(n) if n else None
        run.identification = None
        # the revolution under way straddles the change: its end starts the new chain
        if run.crossing is not None:
            run.crossing.breaks = True

    def _new_fitter(self) -> None:
        """The fitted cycle's fitter for the current nominal values, on no samples yet."""
        if self._fitter is not None:
            self._fitter.close()
            self._fitter = None
        if self.options["fit_mode"] != "disabled":
            fit_options = {"tolerance_deg": self.options["tolerance_deg"],
                           "window_revolutions": self.options["fit_window_revolutions"]}
            self._fitter = make_fitter(self.options["fit_mode"], self.values, fit_options, self._background_ok)

    def close(self) -> None:
        """Stop the fitted cycle's worker, if any (the estimator still answers from what it has)."""
        if self._fitter is not None:
            self._fitter.close()

    def finish(self) -> None:
        """The end of the data: a last fit of every sample (waits for a worker's answer)."""
        if self._fitter is not None and self._run.revolutions:
            fit = self._fitter.final()
            if fit is not None:
                self._run.fitted = fit

    def _reset(self, reason: str) -> None:
        self.counters["resets"] += 1
        self.last_reset = reason
        self._run = _Run()
        self._new_chain()

    # -- samples ----------------------------------------------------------
    def update(self, t_ns: int, positions: Tuple[float, float]) -> bool:
        """One sample: sim time in ns and ``(alpha1, alpha2)`` in rad; True if it was taken.
        Never raises on bad data."""
        c = self.counters
        c["samples_received"] += 1
        try:
            t_ns = int(t_ns)
            a1, a2 = float(positions[0]), float(positions[1])
        except (TypeError, ValueError, IndexError, OverflowError):
            c["invalid_samples"] += 1
            return False
        if not (math.isfinite(a1) and math.isfinite(a2)):
            c["nan_samples"] += 1
            return False
        run = self._run
        gap = False
        if run.last_ns is not None:
            if t_ns == run.last_ns:
                c["duplicate_stamps"] += 1
                return False
            if t_ns < run.last_ns:
                if run.last_ns - t_ns > self.options["reset_jump_samples"] * self.dt_ns:
                    self._reset(f"time jumped back from {run.last_ns * 1e-9:.3f} s to {t_ns * 1e-9:.3f} s")
                    run = self._run
                else:
                    c["out_of_order_stamps"] += 1
                    return False
            elif t_ns - run.last_ns > 1.5 * self.dt_ns:
                c["gaps"] += 1
                c["missing_samples"] += max(1, int(round((t_ns - run.last_ns) / self.dt_ns)) - 1)
                # a short hole (sensor dropouts) is interpolated over by the cubic stencils, which take
                # the samples' own times; a longer one leaves the revolution without a mean
                gap = t_ns - run.last_ns > self._hole_ns
        c["samples_used"] += 1
        run.last_ns = t_ns

        k = mat_t_vec(self._s, k_from_alpha(a1, a2))  # seed 000 eq. (7.4), k_zeta = S k_xi
        rho = math.atan2(math.hypot(k[0], k[1]), k[2])  # eq. (2.2)
        run.rho_last, run.k_last = rho, k
        if abs(math.cos(a2)) < self._lock_cos:
            c["gimbal_lock_samples"] += 1
            if not run.locked:
                run.locked, run.lock_t_s = True, t_ns * 1e-9
                # Heading for the pole on an equatorial base *is* heading for lock
                # (the outer-ring axis is Earth's axis): the verdict stays NO_CYCLE.
                if run.state != "NO_CYCLE":
                    run.state = "GIMBAL_LOCK"
        tau = t_ns * 1e-9 * self.earth_rate
        run.data_only_predictor.add(tau, a1, a2)
        if self._fitter is not None:
            self._fitter.add(tau, a1, a2)
        run.tau.append(tau)
        run.rho.append(rho)
        # coordinates in the section's frame: the Earth frame turned by SECTION_SIGMA about xi3
        run.k1.append(self._cs * k[0] + self._ss * k[1])
        run.k2.append(self._cs * k[1] - self._ss * k[0])
        run.k3.append(k[2])
        run.gap.append(gap)
        self._polar_sample(a1, a2, gap, rho)
        if run.state == "WAITING" and self._no_cycle:
            self._heading_for_pole(tau, k[2])
        if len(run.tau) >= 4:
            self._check_crossing()
        return True

    def _trim(self, start: int) -> None:
        run = self._run
        for buf in (run.tau, run.rho, run.k1, run.k2, run.k3, run.gap):
            del buf[:start]
        if run.crossing is not None:
            run.crossing.index -= start

    def _check_crossing(self) -> None:
        """Is there a section crossing between the two samples before the newest?

        The newest sample completes the 4-point stencil around that interval.
        """
        run = self._run
        n = len(run.tau)
        i = n - 3  # crossing between i and i + 1, stencil i-1 .. i+2
        k2a, k2b = run.k2[i], run.k2[i + 1]
        # sigma decreasing through SECTION_SIGMA: k2 (section frame) from + to -, on the k1 > 0 side
        if not (k2a > 0.0 >= k2b and run.k1[i] > 0.0 and run.k1[i + 1] > 0.0):
            if run.crossing is not None and run.tau[-1] - run.crossing.tau > _MAX_RETURN_TAU:
                # no return (the axis stopped winding round Earth's axis, or a long gap): the chain ends
                run.crossing = None
                run.chain = []
                run.means, run.mean_starts = [], []
            if run.crossing is None and n > self.samples_per_revolution:
                self._trim(n - 3)  # keep memory bounded while nothing crosses
            return
        st = slice(i - 1, i + 3)
        ts = run.tau[st]
        if run.crossing is not None and ts[1] - run.crossing.tau < _MIN_RETURN_TAU:
            return  # noise about the section, not a new revolution
        tc = cubic_root(ts, run.k2[st])
        mu = max(-1.0, min(1.0, cubic_value(ts, run.k3[st], tc)))
        exact = not any(run.gap[i:i + 3])
        new = _Crossing(tc, mu, i, exact)
        if run.crossing is not None:
            self._revolution(run.crossing, new)
        run.crossing = new
        self._trim(i - 1)

    def _revolution(self, a: _Crossing, b: _Crossing) -> None:
        """Close the revolution between two crossings: mean rho, section pair, fits, state."""
        run = self._run
        duration = b.tau - a.tau
        plausible = a.exact and b.exact and _MIN_RETURN_TAU < duration < _MAX_RETURN_TAU
        returns_ok = plausible and not a.breaks
        complete = plausible and not any(run.gap[a.index:b.index + 3])
        mean_deg: Optional[float] = None
        if complete:
            tau = np.asarray(run.tau)
            rho = np.asarray(run.rho)
            lo, hi = a.index, b.index
            # stencils m-1..m+2 for the intervals [m, m+1], m = lo..hi
            idx = np.arange(lo, hi + 1)[:, None] + np.arange(-1, 3)[None, :]
            lower = tau[lo:hi + 1].copy()
            upper = tau[lo + 1:hi + 2].copy()
            lower[0] = a.tau
            upper[-1] = b.tau
            integral = float(np.sum(cubic_integral(tau[idx], rho[idx], lower, upper)))
            mean_deg = math.degrees(integral / duration)
        else:
            self.counters["incomplete_revolutions"] += 1
        run.revolutions += 1
        t_of = 1.0 / self.earth_rate
        rev = Revolution(run.revolutions, a.tau * t_of, b.tau * t_of, duration, a.mu, b.mu, mean_deg,
                         returns_ok, complete)
        run.history.append(rev)
        run.last_section_mu = b.mu
        run.last_duration_tau = duration
        # section chain: consecutive plausible returns only
        if returns_ok:
            if not run.chain:
                run.chain.append(a.mu)
            run.chain.append(b.mu)
            if run.ident is not None:
                row = identify_drift_rows(a.mu, b.mu, duration, self.values["latitude_deg"], self.values["base"])
                if row is not None:
                    run.ident.add(row, b.mu - a.mu)
        else:
            run.chain = [b.mu] if b.exact else []
        if complete:
            run.last_mean_deg = mean_deg
            if returns_ok:
                run.means.append(mean_deg)
                run.mean_starts.append(a.mu)
        self._refit()
        self._step_state(rev)

    def _refit(self) -> None:
        run = self._run
        run.data_only = run.data_only_predictor.prediction()
        if self._fitter is not None:
            self._fitter.request()
            fit = self._fitter.latest()
            if fit is not None:
                run.fitted = fit
        if run.ident is not None:
            sol = run.ident.solve()
            if sol is not None:
                x, residual = sol
                names = ("m21", "m22", "mc1")[: len(x)]
                trial = dict(self.values)
                trial.update(dict(zip(names, (float(v) for v in x))))
                try:
                    cycles = self._predictor(trial, exact=False).first_order
                except Exception:  # noqa: BLE001 - identified values may be absurd early on
                    cycles = ()
                run.identification = Identification(names, tuple(float(v) for v in x), residual,
                                                    run.ident.rows, tuple(cycles))

    def _heading_for_pole(self, tau: float, mu: float) -> None:
        """Before the first revolution: with no cycle to reach, is the axis heading for a pole?

        On an equatorial base such an axis reaches gimbal lock within a
        revolution or two (Fig. 2, curve 1), so waiting for a full one would
        report nothing before the error.  A quarter revolution of data and a
        clear growth of |mu| (beyond the O(epsilon) ripple within a
        revolution) are enough.
        """
        run = self._run
        if run.start is None:
            run.start = (tau, mu)
            return
        tau0, mu0 = run.start
        if tau - tau0 >= 0.5 * math.pi and abs(mu) - abs(mu0) > 0.05:
            run.state = "NO_CYCLE"

    # -- polar regime (seed 000, section 8) --------------------------------
    def _polar_sample(self, a1: float, a2: float, gap: bool, rho: float) -> None:
        run = self._run
        if self.values["base"] != "polar":
            return
        n = self.samples_per_revolution
        # alpha1 wrapped: near the pole it is small, whatever turns the ring made before
        run.polar_a1.append(math.remainder(a1, TWO_PI))
        run.polar_a2.append(a2)
        run.polar_gap.append(gap)
        while len(run.polar_a1) > n:
            run.polar_a1.popleft()
            run.polar_a2.popleft()
            run.polar_gap.popleft()
        limit = math.radians(self.options["polar_rho_deg"])
        inside = rho < limit
        run.polar_since_fit += 1
        if inside and len(run.polar_a1) >= n // 2 and (run.spiral is None or run.polar_since_fit >= n // 4):
            ok = [not g for g in list(run.polar_gap)[1:]]
            run.spiral = fit_spiral(run.polar_a1, run.polar_a2, self.dtau, ok)
            run.polar_since_fit = 0
        was = run.polar
        # hysteresis: leave the regime only clearly outside it
        run.polar = run.spiral is not None and (rho < limit if not was else rho < 1.2 * limit)
        if run.polar and not run.locked:
            run.state = "POLAR_FOCUS"
        elif was and not run.polar and not run.locked:
            run.state = "WAITING"  # until the next revolution says more
            run.spiral = None

    # -- state machine ------------------------------------------------------
    def _cycles(self) -> Tuple[Tuple[Any, ...], Optional[str]]:
        """Cycles to judge against and their source: the exact ones, else (exact theory
        missing) the first-order ones; ``((), None)`` without any theory."""
        p = self.predictions
        if p.exact is not None:
            return p.exact, "exact"
        if not any(e.startswith("first order") for e in p.errors):
            return p.first_order, "first order"
        return (), None

    @staticmethod
    def _cycle_mu(c: Any) -> float:
        return c.section_mu if isinstance(c, ExactCycle) else c.mu

    @staticmethod
    def _cycle_rho_deg(c: Any) -> float:
        return c.mean_rho_deg if isinstance(c, ExactCycle) else c.rho_deg

    def _target(self, mu: float) -> Optional[Any]:
        stable = [c for c in self._cycles()[0] if c.stable]
        if not stable:
            return None
        return min(stable, key=lambda c: abs(self._cycle_mu(c) - mu))

    def _judge(self, rev: Revolution, target: Any) -> "Judgement":
        """Is this revolution's mean within ``tolerance_deg`` of the cycle, at 95% confidence?

        The cycle is the full model's for the nominal torques, unless the fitted
        cycle's 95% interval excludes it: then the data say the nominal torques are
        off, and the fitted cycle (with its interval) is the target.  The mean's own
        standard error is the data-only summary's of the same revolution (noise and
        boundary jitter; zero for clean data).
        """
        nominal = self._cycle_rho_deg(target)
        fit = self._run.fitted
        cycle, half, source = nominal, 0.0, "nominal"
        if fit is not None and fit.status == "ok" and fit.ci95_deg is not None:
            lo, hi = fit.ci95_deg
            if not lo - CYCLE_ACCURACY_DEG <= nominal <= hi + CYCLE_ACCURACY_DEG:
                cycle, half, source = float(fit.mean_rho_deg), 0.5 * (hi - lo), "fitted"
        summaries = self._run.data_only_predictor.revolutions
        se = math.degrees(summaries[-1].mean_rho_se) if summaries and summaries[-1].complete else 0.0
        u = Z95 * math.hypot(se, half / Z95)
        d = abs(rev.mean_rho_deg - cycle)
        tol = float(self.options["tolerance_deg"])
        verdict = "inside" if d + u <= tol else ("outside" if d - u > tol else "undecided")
        return Judgement(cycle, half, source, d, u, Z95 * se, verdict)

    def _towards(self, rev: Revolution, target: Any, step: float, mu: float) -> Optional[bool]:
        """Is the axis heading for the target cycle?  None: the data cannot tell.

        From the distance of consecutive revolution means to the cycle, when both
        have a mean: a change within 2.8 standard errors of the difference is noise.
        Otherwise from the section values' step, as far as it goes."""
        run = self._run
        if run.hold > 0:
            return True
        j = run.judged
        history = run.history
        prev = history[-2] if len(history) >= 2 else None
        if (rev.complete and j is not None and prev is not None and prev.mean_rho_deg is not None
                and prev.index == rev.index - 1):
            now_d = abs(rev.mean_rho_deg - j.cycle_deg)
            prev_d = abs(prev.mean_rho_deg - j.cycle_deg)
            noise = 2.0 * math.sqrt(2.0) * j.noise_u_deg / Z95
            if now_d < prev_d - noise:
                return True
            if now_d > prev_d + noise:
                return False
            return None
        towards = step * (self._cycle_mu(target) - mu) > 0.0
        if not towards and j is not None and j.verdict != "outside":
            return None  # within the tolerance's reach: a step against the cycle is noise
        return towards

    def _step_state(self, rev: Revolution) -> None:
        run = self._run
        if run.locked or run.polar:
            return
        if not rev.returns_ok and run.state == "WAITING":
            return
        mu = rev.mu_end
        target = self._target(mu)
        hold = int(self.options["hold_revolutions"])
        if rev.complete and target is not None:
            j = run.judged = self._judge(rev, target)
            if j.verdict == "inside":
                run.hold += 1
                run.undecided = 0
            elif j.verdict == "outside":
                run.hold = 0
                run.undecided = 0
            else:
                run.undecided += 1  # the hold neither grows nor restarts: no flip-flop on noise
        elif rev.complete:
            run.hold = 0
        if target is not None and run.hold >= hold:
            run.state = "CONVERGED"
            return
        cycles, source = self._cycles()
        if not cycles and source is not None:
            run.state = "NO_CYCLE"
            return
        j = run.judged
        if target is not None and j is not None and j.verdict == "undecided" and (
                j.noise_u_deg >= float(self.options["tolerance_deg"]) or run.undecided >= 2 * hold):
            # a revolution mean's own noise is as large as the tolerance (more revolutions will not
            # help), or the means have sat on its edge for twice the hold: this cannot be decided here
            run.state = "INCONCLUSIVE"
            return
        if run.state == "INCONCLUSIVE" and j is not None and j.verdict == "undecided":
            return  # still on the tolerance's edge: no flip back and forth
        if not rev.returns_ok:
            return  # no direction from this revolution: keep the state
        step = rev.mu_end - rev.mu_start
        if target is not None:
            towards = self._towards(rev, target, step, mu)
            if towards is None:  # the change is within the noise: no new direction
                if run.state not in ("CONVERGING", "DIVERGING"):
                    run.state = "CONVERGING"
                return
            run.state = "CONVERGING" if towards else "DIVERGING"
        elif cycles:
            run.state = "DIVERGING"  # only unstable cycles: the axis is leaving one
        else:
            # no theory to judge by: the data-only prediction decides once it has an answer
            d = run.data_only
            attracting = d is None or not d.ok or d.multiplier is None or abs(d.multiplier) < 1.0
            run.state = "CONVERGING" if attracting else "DIVERGING"

    # -- results ----------------------------------------------------------
    @property
    def state(self) -> str:
        return self._run.state

    @property
    def revolutions(self) -> int:
        return self._run.revolutions

    @property
    def rho_mean_deg(self) -> Optional[float]:
        """Mean cone angle of the last complete revolution, degrees."""
        return self._run.last_mean_deg

    @property
    def history(self) -> List[Revolution]:
        return list(self._run.history)

    @property
    def data_only(self) -> Optional[DataOnlyPrediction]:
        return self._run.data_only

    @property
    def fitted(self) -> Optional[FittedCycle]:
        """The fitted cycle's latest answer (None before the first refit, or with fit_mode disabled)."""
        return self._run.fitted

    @property
    def identification(self) -> Optional[Identification]:
        return self._run.identification

    @property
    def spiral(self) -> Optional[SpiralFit]:
        return self._run.spiral

    def last_revolution_mean_deg(self) -> Optional[float]:
        """Mean cone angle of the revolution completed last (None if it had gaps), degrees."""
        history = self._run.history
        return history[-1].mean_rho_deg if history else None

    def marker_cycles(self) -> List[MarkerCycle]:
        """The exact cycles, then the first-order ones, as cones to draw."""
        p = self.predictions
        return ([MarkerCycle(c.mean_rho_deg, "exact", c.stable) for c in p.exact or ()]
                + [MarkerCycle(c.rho_deg, "first_order", c.stable) for c in p.first_order])

    def spin_axis(self) -> Optional[Tuple[float, float, float]]:
        """The last sample's spin axis in the Earth frame."""
        return self._run.k_last

    def instantaneous_deg(self) -> float:
        r = self._run.rho_last
        return math.nan if r is None else math.degrees(r)

    def _first_order_stable(self) -> Optional[FirstOrderCycle]:
        stable = [c for c in self.predictions.first_order if c.stable]
        mu = self._run.last_section_mu
        if not stable:
            return None
        if mu is None:
            return stable[0]
        return min(stable, key=lambda c: abs(c.mu - mu))

    def _exact_stable(self) -> Optional[ExactCycle]:
        p = self.predictions.exact
        stable = [c for c in (p or ()) if c.stable]
        if not stable:
            return None
        mu = self._run.last_section_mu
        if mu is None:
            return stable[0]
        return min(stable, key=lambda c: abs(c.section_mu - mu))

    def verdict(self) -> Verdict:
        run = self._run
        state = run.state
        v: Dict[str, Value] = {"state": state, "revolutions": run.revolutions}
        if run.rho_last is not None:
            v["rho_deg"] = math.degrees(run.rho_last)
        if run.last_mean_deg is not None:
            v["rho_mean_deg"] = run.last_mean_deg
        if run.last_section_mu is not None:
            v["section_rho_deg"] = rho_deg_of_mu(run.last_section_mu)
        if run.last_duration_tau is not None:
            v["revolution_period_tau"] = run.last_duration_tau
        v["hold_revolutions"] = run.hold
        fo, ex = self._first_order_stable(), self._exact_stable()
        if fo is not None:
            v["first_order_rho_deg"] = fo.rho_deg
        if ex is not None:
            v["exact_rho_deg"] = ex.mean_rho_deg
            v["exact_section_rho_deg"] = ex.section_rho_deg
            v["exact_multiplier"] = ex.multiplier
            v["exact_period_tau"] = ex.period_tau
        gap = None
        if fo is not None and ex is not None:
            gap = fo.rho_deg - ex.mean_rho_deg
            v["first_order_gap_deg"] = gap
        if ex is not None and run.last_mean_deg is not None:
            v["error_deg"] = run.last_mean_deg - ex.mean_rho_deg
        if run.data_only is not None:
            d = run.data_only
            v["data_only_status"] = d.status
            if d.ok:
                v["data_only_multiplier"] = d.multiplier
                v["data_only_multiplier_ci95_low"], v["data_only_multiplier_ci95_high"] = d.multiplier_ci95
                if d.section_rho_deg is not None:
                    v["data_only_section_rho_deg"] = d.section_rho_deg
                if d.mean_rho_deg is not None:
                    v["data_only_rho_deg"] = d.mean_rho_deg
                    v["data_only_rho_ci95_low_deg"], v["data_only_rho_ci95_high_deg"] = d.mean_rho_ci95_deg
        fit = run.fitted
        if fit is not None:
            v["fit_status"] = fit.status
            if fit.status == "ok":
                v["fitted_rho_deg"] = fit.mean_rho_deg
                v["fitted_rho_ci95_low_deg"], v["fitted_rho_ci95_high_deg"] = fit.ci95_deg
                v["fitted_multiplier"] = fit.multiplier
                v["fitted_multiplier_ci95_low"], v["fitted_multiplier_ci95_high"] = fit.multiplier_ci95
            if fit.status in ("ok", "no_cycle"):
                for name, value in fit.torques.items():
                    v[f"fitted_{name}"] = value
                    v[f"fitted_{name}_sd"] = fit.torques_sd.get(name, 0.0)
                if fit.bias_rad is not None:
                    v["fitted_bias1_rad"], v["fitted_bias2_rad"] = fit.bias_rad
                if fit.noise_rad is not None:
                    v["fitted_noise_rad"] = fit.noise_rad
                v["fitted_revolutions_used"] = fit.revolutions_used
        j = run.judged
        if j is not None:
            v["judged_against"] = j.source
            v["judged_cycle_deg"] = j.cycle_deg
            v["judged_uncertainty_deg"] = j.u_deg
        eta = self.eta_revolutions()
        if eta is not None:
            v["eta_revolutions"] = eta
        if run.identification is not None:
            ident = run.identification
            for name, value in zip(ident.names, ident.values):
                v[f"identified_{name}"] = value
            v["identified_residual"] = ident.residual
            st = [c for c in ident.cycles if c.stable]
            if st:
                v["identified_rho_deg"] = st[0].rho_deg
        if run.spiral is not None:
            s = run.spiral
            v.update({"fit_alpha1c_deg": math.degrees(s.alpha1c), "fit_alpha2c_deg": math.degrees(s.alpha2c),
                      "fit_lambda": s.lam, "fit_nu": s.nu})
        for prefix, pf in (("theory", self.predictions.polar_focus),
                           ("theory_exact", self.predictions.polar_focus_exact)):
            if pf is not None:
                v.update({f"{prefix}_alpha1c_deg": math.degrees(pf.alpha1c),
                          f"{prefix}_alpha2c_deg": math.degrees(pf.alpha2c),
                          f"{prefix}_lambda": pf.lam, f"{prefix}_nu": pf.nu})
        v.update(self.counters)
        if self.last_reset:
            v["last_reset"] = self.last_reset
        if self.predictions.errors:
            v["prediction_errors"] = "; ".join(self.predictions.errors)
        level, message = self._describe(state, ex, fo, gap)
        if j is not None and j.source == "fitted" and state in ("CONVERGED", "CONVERGING", "INCONCLUSIVE"):
            message += (f"; judged against the fitted cycle {j.cycle_deg:.3f} deg: the data exclude the "
                        "nominal torques' cycle")
        return Verdict(state, level, message, state == "CONVERGED", v)

    def eta_revolutions(self) -> Optional[float]:
        """Revolutions until the mean is within tolerance of the cycle it is judged by, from the
        fitted multiplier (the nominal cycle's without a fit); 0 once within; None: no attracting cycle."""
        run = self._run
        j = run.judged
        if j is None or run.state not in ("CONVERGING", "CONVERGED", "INCONCLUSIVE"):
            return None
        if run.state == "CONVERGED":
            return 0.0
        fit = run.fitted
        q = fit.multiplier if fit is not None and fit.status == "ok" else None
        if q is None:
            ex = self._exact_stable()
            q = ex.multiplier if ex is not None else None
        if q is None:
            return None
        return eta_revolutions(j.distance_deg, float(self.options["tolerance_deg"]), q)

    def _describe(self, state: str, ex: Optional[ExactCycle], fo: Optional[FirstOrderCycle],
                  gap: Optional[float]) -> Tuple[int, str]:
        run = self._run
        mean = run.last_mean_deg
        mean_text = f"mean rho {mean:.3f} deg" if mean is not None else "no complete revolution yet"
        gap_text = (f"; first order {fo.rho_deg:.3f} deg is {gap:+.3f} deg off the exact cycle"
                    if gap is not None and fo is not None else "")
        target = ex.mean_rho_deg if ex is not None else (fo.rho_deg if fo is not None else None)
        if state == "GIMBAL_LOCK":
            level, text = ERROR, (f"gimbal lock: alpha2 within {self.options['gimbal_lock_margin_deg']:g} deg of "
                                  f"+-90 deg at t = {run.lock_t_s:.0f} s")
        elif state == "POLAR_FOCUS":
            s = run.spiral
            way = "in" if s is not None and s.lam > 0 else "out"
            level = OK if way == "in" else WARN
            text = f"polar focus: spiralling {way}"
            if s is not None:
                text += (f" about alpha = ({math.degrees(s.alpha1c):.3f}, {math.degrees(s.alpha2c):.3f}) deg, "
                         f"lambda {s.lam:.4f}, nu {s.nu:.4f}")
        elif state == "WAITING":
            level, text = WARN, f"waiting for a full revolution ({run.revolutions} so far)"
        elif state == "CONVERGED":
            level, text = OK, f"converged: {mean_text}, exact cycle {target:.3f} deg{gap_text}"
        elif state == "CONVERGING":
            level = WARN
            text = f"converging: {mean_text}" + (f", towards {target:.3f} deg" if target is not None else "") + gap_text
            eta = self.eta_revolutions()
            if eta is not None:
                text += f"; within {self.options['tolerance_deg']:g} deg in about {math.ceil(eta)} revolutions"
        elif state == "INCONCLUSIVE":
            j = run.judged
            level = WARN
            text = (f"inconclusive: {mean_text} against {j.cycle_deg:.3f} deg +- {j.u_deg:.3f} deg (95%), "
                    f"tolerance {self.options['tolerance_deg']:g} deg: the noise does not let the data decide"
                    if j is not None else "inconclusive")
        elif state == "DIVERGING":
            mu = run.last_section_mu
            unstable = [c for c in self._cycles()[0] if not c.stable]
            away = ""
            if unstable and mu is not None:
                near = min(unstable, key=lambda c: abs(self._cycle_mu(c) - mu))
                away = f" at {self._cycle_rho_deg(near):.3f} deg"
            level, text = ERROR, f"diverging: leaving the unstable cycle{away}, {mean_text}"
        else:  # NO_CYCLE
            level, text = ERROR, f"no cycle exists: the axis heads for a pole, {mean_text}"
            if run.locked:
                text += f"; gimbal lock reached at t = {run.lock_t_s:.0f} s"
        bad = {k: self.counters[k] for k in COUNTERS[2:] if k not in ("incomplete_revolutions",
                                                                      "gimbal_lock_samples") and self.counters[k]}
        if bad:
            text += "; bad data: " + ", ".join(f"{k} {n}" for k, n in bad.items())
        if self.last_reset:
            text += f"; reset {self.counters['resets']}x, last: {self.last_reset}"
        return level, text

    def summary(self) -> Dict[str, Any]:
        v = self.verdict()
        run = self._run
        return {
            "verdict": v.state,
            "level": v.level,
            "message": v.message,
            "converged": v.converged,
            "revolutions": run.revolutions,
            "rho_mean_deg": run.last_mean_deg,
            "predicted": self.predictions.to_json(),
            "data_only": None if run.data_only is None else run.data_only.to_json(),
            "fitted_cycle": None if run.fitted is None else run.fitted.to_json(),
            "identified": None if run.identification is None else run.identification.to_json(),
            "polar_fit": None if run.spiral is None else run.spiral.to_json(),
            "counters": dict(self.counters),
            "last_reset": self.last_reset,
        }
