"""The fitter the monitor feeds: samples in a sliding window, warm-started refits, the verdict's inputs.

Cost is bounded by the window (option ``window_revolutions``, default 10);
the gimbal angles at the window's first sample are unknowns of the fit, so
nothing before the window is needed.  A refit once per revolution is
warm-started from the previous one: one model run of the window (plus a cold
start's spans of 1, 3, 9 ... revolutions the first time), a few return maps to
follow the cycle (:func:`.intervals.track_cycle`; exact.cycles' full scan only
when that fails), and one pass for the gradient.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace
from typing import Any, Deque, Dict, Mapping, Optional, Sequence, Tuple

import numpy as np

from gyro_sim.model.esg import EsgParams, alpha_from_k
from gyro_sim.model.stepper import esg_params
from gyro_sim.theory import ExactCycle, exact

from ..sample_check import BadSample, read_sample
from .intervals import (
    choose_cycle,
    ci95_halfwidths,
    cycle_gradient,
    eta_revolutions,
    first_order_guess,
    mean_rho_deg,
    robust_covariance,
    track_cycle,
)
from .report import FittedCycle, Residuals
from .residuals import LOCK_COS_MIN, TORQUES, predict
from .solver import ACCEPT_SD, Fit, FitError, least_squares

__all__ = ["DEFAULT_OPTIONS", "MAX_LAG1", "MODEL_FLOOR_RAD", "COND_MAX", "CycleFitter"]

TWO_PI = 2.0 * math.pi
#: Options of :class:`CycleFitter` and their defaults.
DEFAULT_OPTIONS: Dict[str, float] = {
    # the ETA counts revolutions until the measured mean is this close to the cycle
    "tolerance_deg": 0.05,
    # the fit uses at most this many revolutions of the most recent samples
    "window_revolutions": 10.0,
    # below this span of data, or this many samples, there is no answer
    "min_revolutions": 0.9,
    "min_samples": 60,
    # a 95% half-width above this is reported as not enough data: the delta
    # method's linearisation is not trusted that far
    "max_halfwidth_deg": 2.0,
}
#: Residuals of a model that describes the data are white noise plus the slow
#: noise the interval models (a wandering bias, a drift torque's noise:
#: .walk_cov); a lag-1 autocorrelation above this means they are mostly a
#: smooth misfit (a torque changed in the window, a wrong base or latitude):
#: no answer.  Measured (bench/bench_coverage.py, 40 seeds of each noise at 3
#: and 8 revolutions): at most 0.67 with those noises, whose intervals cover
#: (a bias instability reaches 0.61 and was refused at 0.5 in 17 of 40 fits
#: at 8 revolutions); 0.95 to 1.00 for a latitude 0.8 to 36 deg off.
MAX_LAG1 = 0.8
#: Residuals below this RMS are the fit's own integration error, not a misfit: the
#: data are noise-free (the simulator without a sensor model), where the model is
#: exact and its residuals are smooth (correlated) rounding; no whiteness test then.
MODEL_FLOOR_RAD = 1e-7
#: A scaled Jacobian whose condition number exceeds this leaves a torque
#: unidentified: the most collinear torque is fixed at its nominal value.
COND_MAX = 1e6


class CycleFitter:
    """Collects gimbal samples and fits the full model to a sliding window of them.

    ``add`` is O(1); ``refit`` runs the fit on the last
    ``window_revolutions`` revolutions of samples (so its cost stops growing
    once the window is full), warm-started from the previous fit when there
    is one (the angles at the new window start taken from its trajectory),
    else grown from one revolution by spans tripling each time so that a 30% error in
    the nominal torques is corrected before the phase error accumulates.

    When the torques of the run itself change, the window mixes two models:
    the caller should :meth:`reset`.
    """

    def __init__(self, values: Mapping[str, Any], options: Optional[Mapping[str, Any]] = None, *,
                 fixed_torques: Sequence[str] = ()):
        unknown = [t for t in fixed_torques if t not in TORQUES]
        if unknown:
            raise ValueError(f"fixed_torques: unknown torque(s) {', '.join(map(repr, unknown))}; "
                             f"expected some of {', '.join(TORQUES)}")
        #: torques held at their nominal values by the caller's choice (known
        #: to be zero on this rig, say); the others are fitted if identifiable
        self.fixed_torques = tuple(t for t in TORQUES if t in fixed_torques)
        opts = dict(DEFAULT_OPTIONS)
        for name in DEFAULT_OPTIONS:
            if options is not None and name in options:
                value = options[name]
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                        or value <= 0:
                    raise ValueError(f"option {name} must be a positive number, got {value!r}")
                opts[name] = float(value)
        self.options = opts
        self._tau: Deque[float] = deque()
        self._a1: Deque[float] = deque()
        self._a2: Deque[float] = deque()
        self.skipped = 0
        self._prev: Optional[Fit] = None
        self._cycle: Optional[ExactCycle] = None
        self.set_nominal(values)

    def set_nominal(self, values: Mapping[str, Any]) -> None:
        """New nominal parameters (the run's /gyro/config): the next fit starts from them.

        Raises ValueError naming a missing or bad value.
        """
        try:
            params = esg_params(values)
        except KeyError as exc:
            raise ValueError(f"nominal parameters lack {exc.args[0]!r}") from None
        except (TypeError, ValueError) as exc:
            raise ValueError(f"bad nominal parameters: {exc}") from None
        self.params = params
        self.nominal = {t: float(getattr(params, t)) for t in TORQUES}
        # the residuals' Allan deviation is in seconds, and knows the readout's step
        self._earth_rate = float(values["earth_rate"])
        step = values.get("quantization_rad")
        self._quantization = float(step) if step else None
        self._prev = None
        self._cycle = None

    def reset(self) -> None:
        """Forget every sample and the previous fit (a new run)."""
        self._tau.clear()
        self._a1.clear()
        self._a2.clear()
        self.skipped = 0
        self._prev = None
        self._cycle = None

    def add(self, tau: float, alpha1: float, alpha2: float) -> None:
        """One sample: ``tau = t_s * earth_rate``, the measured ring angles (rad).

        Non-finite samples and samples not later than the last are skipped
        and counted.  Samples that fall out of the window are dropped.
        """
        try:
            tau, alpha1, alpha2 = read_sample(tau, (alpha1, alpha2), stamp_ns=False)
        except BadSample:
            self.skipped += 1
            return
        if self._tau and tau <= self._tau[-1]:
            self.skipped += 1
            return
        self._tau.append(tau)
        self._a1.append(alpha1)
        self._a2.append(alpha2)
        span = self.options["window_revolutions"] * TWO_PI
        while tau - self._tau[0] > span:
            self._tau.popleft()
            self._a1.popleft()
            self._a2.popleft()

    @property
    def samples(self) -> int:
        return len(self._tau)

    # -- the fit ----------------------------------------------------------------
    def refit(self) -> FittedCycle:
        """Fit the samples in the window; never raises on bad data."""
        tau = np.fromiter(self._tau, float, len(self._tau))
        y1 = np.fromiter(self._a1, float, len(self._a1))
        y2 = np.fromiter(self._a2, float, len(self._a2))
        keep = np.abs(np.cos(y2)) >= LOCK_COS_MIN
        tau, y1, y2 = tau[keep], y1[keep], y2[keep]
        skipped = self.skipped + int(np.count_nonzero(~keep))
        n = len(tau)
        revs = float((tau[-1] - tau[0]) / TWO_PI) if n else 0.0
        base = dict(revolutions_used=revs, samples_used=n, samples_skipped=skipped)
        if n < self.options["min_samples"] or revs < self.options["min_revolutions"]:
            return FittedCycle("not_enough_data",
                               f"{n} samples over {revs:.3g} revolutions; the fit needs at least "
                               f"{self.options['min_samples']:.0f} samples over "
                               f"{self.options['min_revolutions']:g} revolutions", **base)
        warm = self._prev is not None
        try:
            fit = self._fit(tau, y1, y2)
        except (FitError, ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            self._prev = self._cycle = None
            return FittedCycle("failed", f"the fit failed: {exc}", **base)
        self._prev = fit
        result = self._result(fit, tau, y1, y2, base)
        if result.status == "failed" and warm:
            # a warm start from a fit of fewer revolutions (the torques started at 0, far off) can
            # settle in a local minimum that misfits these data: start cold once, as a first fit does
            self._prev = self._cycle = None
            return self.refit()
        return result

    def _fit(self, tau: np.ndarray, y1: np.ndarray, y2: np.ndarray) -> Fit:
        prev = self._prev
        if prev is not None and prev.tau0 <= tau[0] <= prev.tau1:
            k = prev.run.at(tau[:1])[0, :, 0].real
            b1, b2 = prev.z[-2], prev.z[-1]
            a1, a2 = alpha_from_k([float(c) for c in k], float(y1[0] - b1))
            z0 = np.array([a1, a2] + [prev.torques[t] for t in prev.free] + [b1, b2])
            try:
                return least_squares(self.params, prev.free, self.nominal, z0, tau, y1, y2, ACCEPT_SD)
            except FitError:
                pass  # fall back to a cold start below
        free = self._identifiable(tau, y1, y2)
        z = np.array([y1[0], y2[0]] + [self.nominal[t] for t in free] + [0.0, 0.0])
        end = tau[0] + TWO_PI
        while True:
            part = tau <= end
            fit = least_squares(self.params, free, self.nominal, z, tau[part], y1[part], y2[part])
            if part[-1]:
                return fit
            z = fit.z
            end = tau[0] + 3.0 * (end - tau[0])

    def _identifiable(self, tau: np.ndarray, y1: np.ndarray, y2: np.ndarray) -> Tuple[str, ...]:
        """Torques the window's data can tell apart, from the Jacobian at the nominal values.

        While the column-scaled Jacobian's condition number exceeds
        :data:`COND_MAX`, the torque with the largest variance inflation
        (diagonal of the scaled inverse Fisher information) is fixed.
        """
        free = [t for t in TORQUES if t not in self.fixed_torques]
        z = np.array([y1[0], y2[0]] + [self.nominal[t] for t in free] + [0.0, 0.0])
        with np.errstate(all="ignore"):
            _, jac, _ = predict(self.params, tuple(free), self.nominal, z, tau, y1)
        if not np.all(np.isfinite(jac)):
            raise FitError("the model is not finite at the nominal torques")
        names = tuple(free)
        cols = list(range(jac.shape[1]))
        while free:
            j = jac[:, cols]
            scale = np.sqrt(np.einsum("ij,ij->j", j, j))
            js = j / np.where(scale > 0.0, scale, 1.0)
            info = js.T @ js
            ev = np.linalg.eigvalsh(info)  # squares of the singular values of js
            if np.all(scale > 0.0) and ev[0] * COND_MAX ** 2 >= ev[-1]:
                break
            info_inv = np.linalg.pinv(info)
            torque_cols = [i for i, c in enumerate(cols) if 2 <= c < 2 + len(names)]
            worst = max(torque_cols, key=lambda i: (info_inv[i, i] if scale[i] > 0.0 else math.inf))
            free.remove(names[cols[worst] - 2])
            del cols[worst]
        return tuple(free)

    def _find_cycle(self, params: EsgParams, free: Sequence[str], rho_now_deg: float
                    ) -> Tuple[Sequence[ExactCycle], Optional[ExactCycle], Optional[np.ndarray]]:
        """``(cycles scanned, the stable cycle, its gradient)`` for the fitted torques.

        The cycle is followed from the previous refit's (or the first-order
        one) when that converges to a stable cycle; otherwise it is the
        stable cycle of exact.cycles nearest the current mean rho.  No cycle:
        None; a cycle whose gradient cannot be taken: no gradient.
        """
        tracked = track_cycle(params, self._cycle or first_order_guess(params))
        if tracked is not None and tracked.stable:
            out = cycle_gradient(params, tracked, free)
            if out is not None and abs(out[1]) < 1.0:
                return (), replace(tracked, multiplier=out[1]), out[0]
        found = exact.cycles(params)
        best = choose_cycle(found, rho_now_deg)
        out = cycle_gradient(params, best, free) if best is not None else None
        if best is None or out is None:
            return found, best, None
        return found, replace(best, multiplier=out[1]), out[0]

    def _result(self, fit: Fit, tau: np.ndarray, y1: np.ndarray, y2: np.ndarray,
                base: Dict[str, Any]) -> FittedCycle:
        nf = len(fit.free)
        robust = robust_covariance(fit)
        sd = np.sqrt(np.diag(robust.cov))
        torques_sd = {t: (float(sd[2 + fit.free.index(t)]) if t in fit.free else 0.0) for t in TORQUES}
        b1, b2 = float(fit.z[-2]), float(fit.z[-1])
        fitted = dict(
            torques=dict(fit.torques), torques_sd=torques_sd,
            fixed_torques=tuple(t for t in TORQUES if t not in fit.free),
            bias_rad=(b1, b2), bias_sd_rad=(float(sd[-2]), float(sd[-1])),
            noise_rad=fit.noise, residual_rms_rad=fit.rms, residual_lag1=fit.lag1, iterations=fit.iterations,
            interval_method=robust.method, interval_quantile=robust.quantile,
            residuals=Residuals(fit.tau / self._earth_rate, fit.res.reshape(2, len(fit.tau)).T, self._quantization),
            **base)
        if fit.lag1 > MAX_LAG1 and fit.rms > MODEL_FLOOR_RAD:
            return FittedCycle("failed", f"the residuals are correlated (lag-1 autocorrelation {fit.lag1:.2f} > "
                               f"{MAX_LAG1}): the model does not describe these data", **base)
        try:
            params = replace(self.params, **fit.torques)
        except ValueError as exc:
            return FittedCycle("failed", f"fitted torques are not a model: {exc}", **base)
        rough_now = mean_rho_deg(params, *_last_span(tau, y1 - b1, y2 - b2, TWO_PI))
        found, cycle, grad = self._find_cycle(params, fit.free, rough_now)
        self._cycle = cycle if grad is not None else None
        if cycle is None:
            others = ", ".join(f"{c.mean_rho_deg:.3f} deg (multiplier {c.multiplier:.3f})" for c in found)
            return FittedCycle("no_cycle", "the fitted torques have no stable cycle"
                               + (f"; unstable: {others}" if others else ""), **fitted)
        if grad is None:
            return FittedCycle("failed", "the return map does not exist next to the fitted cycle", **fitted)
        half_rho, half_mult = ci95_halfwidths(grad, robust.cov[2:2 + nf, 2:2 + nf], robust.quantile)
        # today's interval (white residuals), kept for comparison (bench/bench_coverage.py)
        half_white = ci95_halfwidths(grad, fit.cov[2:2 + nf, 2:2 + nf])[0]
        rho_now = mean_rho_deg(params, *_last_span(tau, y1 - b1, y2 - b2, cycle.period_tau))
        if half_rho > self.options["max_halfwidth_deg"]:
            return FittedCycle("not_enough_data",
                               f"the 95% interval of the cycle's mean rho is +-{half_rho:.3g} deg, wider than "
                               f"max_halfwidth_deg = {self.options['max_halfwidth_deg']:g}", **fitted)
        eta = eta_revolutions(abs(rho_now - cycle.mean_rho_deg), self.options["tolerance_deg"], cycle.multiplier)
        unidentified = [t for t in fitted["fixed_torques"] if t not in self.fixed_torques]
        fixed_note = "".join([
            f"; held at nominal by request: {', '.join(self.fixed_torques)}" if self.fixed_torques else "",
            f"; held at nominal (not identifiable here): {', '.join(unidentified)}" if unidentified else ""])
        return FittedCycle(
            "ok", f"fit of {nf} torques, 2 initial angles and 2 biases to {base['samples_used']} samples"
            + fixed_note,
            mean_rho_deg=cycle.mean_rho_deg, ci95_deg=(cycle.mean_rho_deg - half_rho, cycle.mean_rho_deg + half_rho),
            multiplier=cycle.multiplier,
            multiplier_ci95=(cycle.multiplier - half_mult, cycle.multiplier + half_mult),
            ci95_white_deg=(cycle.mean_rho_deg - half_white, cycle.mean_rho_deg + half_white),
            period_tau=cycle.period_tau, section_rho_deg=cycle.section_rho_deg,
            rho_now_deg=rho_now, eta_revolutions=eta, **fitted)


def _last_span(tau: np.ndarray, a1: np.ndarray, a2: np.ndarray,
               span: float) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The samples of the last ``span`` of tau (all of them if the data are shorter)."""
    keep = tau >= tau[-1] - span
    return tau[keep], a1[keep], a2[keep]
