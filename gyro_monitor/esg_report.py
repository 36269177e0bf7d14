"""What the gyroscope's estimator reports: the verdict with its values and message, the JSON
summary, and the revolutions left to the tolerance (pure).

Everything here reads an estimator's results (:class:`EstimatorResults`, which
:class:`~gyro_monitor.esg_estimator.EsgEstimator` has) and changes nothing.
"""

from __future__ import annotations

import math
from typing import Any, Dict, Mapping, Optional, Protocol, Tuple

from gyro_sim.theory import ExactCycle, FirstOrderCycle, rho_deg_of_mu

from .cycle_choice import cycle_mu, cycle_rho_deg, judged_cycles, nearest_cycle
from .cycle_fit import FittedCycle
from .cycle_fit import eta_revolutions as eta_to_tolerance
from .data_only_cycle import DataOnlyPrediction
from .drift_identification import Identification
from .polar_regime import SpiralFit
from .predictions import Predictions
from .residual_noise import noise_key_values
from .verdict import ERROR, OK, WARN, Value, Verdict
from .verdict_machine import ConvergenceMachine

__all__ = ["COUNTERS", "EstimatorResults", "verdict", "summary", "eta_revolutions", "first_order_stable",
           "exact_stable"]

COUNTERS = ("samples_received", "samples_used", "nan_samples", "invalid_samples", "duplicate_stamps",
            "out_of_order_stamps", "gaps", "missing_samples", "incomplete_revolutions", "resets",
            "gimbal_lock_samples")


class EstimatorResults(Protocol):
    """What the report reads of the gyroscope's estimator."""

    @property
    def options(self) -> Mapping[str, Any]: ...
    @property
    def counters(self) -> Mapping[str, int]: ...
    @property
    def last_reset(self) -> Optional[str]: ...
    @property
    def unknown_torques(self) -> Tuple[str, ...]: ...
    @property
    def predictions(self) -> Predictions: ...
    @property
    def machine(self) -> ConvergenceMachine: ...
    @property
    def revolutions(self) -> int: ...
    @property
    def rho_last(self) -> Optional[float]: ...
    @property
    def last_mean_deg(self) -> Optional[float]: ...
    @property
    def last_section_mu(self) -> Optional[float]: ...
    @property
    def last_duration_tau(self) -> Optional[float]: ...
    @property
    def data_only(self) -> Optional[DataOnlyPrediction]: ...
    @property
    def fitted(self) -> Optional[FittedCycle]: ...
    @property
    def identification(self) -> Optional[Identification]: ...
    @property
    def spiral(self) -> Optional[SpiralFit]: ...


def first_order_stable(est: EstimatorResults) -> Optional[FirstOrderCycle]:
    """The stable first-order cycle nearest the last section value."""
    return nearest_cycle(est.predictions.first_order, est.last_section_mu, cycle_mu)


def exact_stable(est: EstimatorResults) -> Optional[ExactCycle]:
    """The stable exact cycle nearest the last section value."""
    return nearest_cycle(est.predictions.exact or (), est.last_section_mu, cycle_mu)


def eta_revolutions(est: EstimatorResults) -> Optional[float]:
    """Revolutions until the mean is within tolerance of the cycle it is judged by, from the
    fitted multiplier (the nominal cycle's without a fit); 0 once within; None: no attracting cycle."""
    m = est.machine
    j = m.judged
    if j is None or m.state not in ("CONVERGING", "CONVERGED", "INCONCLUSIVE"):
        return None
    if m.state == "CONVERGED":
        return 0.0
    fit = est.fitted
    q = fit.multiplier if fit is not None and fit.status == "ok" else None
    if q is None:
        ex = exact_stable(est)
        q = ex.multiplier if ex is not None else None
    if q is None:
        return None
    return eta_to_tolerance(j.distance_deg, float(est.options["tolerance_deg"]), q)


def verdict(est: EstimatorResults) -> Verdict:
    """The current verdict: state, level, one line for people, and the diagnostics values."""
    m = est.machine
    state = m.state
    v: Dict[str, Value] = {"state": state, "revolutions": est.revolutions}
    if est.rho_last is not None:
        v["rho_deg"] = math.degrees(est.rho_last)
    if est.last_mean_deg is not None:
        v["rho_mean_deg"] = est.last_mean_deg
    if est.last_section_mu is not None:
        v["section_rho_deg"] = rho_deg_of_mu(est.last_section_mu)
    if est.last_duration_tau is not None:
        v["revolution_period_tau"] = est.last_duration_tau
    v["hold_revolutions"] = m.hold
    fo, ex = first_order_stable(est), exact_stable(est)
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
    if ex is not None and est.last_mean_deg is not None:
        v["error_deg"] = est.last_mean_deg - ex.mean_rho_deg
    d = est.data_only
    if d is not None:
        v["data_only_status"] = d.status
        if d.ok:
            v["data_only_multiplier"] = d.multiplier
            v["data_only_multiplier_ci95_low"], v["data_only_multiplier_ci95_high"] = d.multiplier_ci95
            if d.section_rho_deg is not None:
                v["data_only_section_rho_deg"] = d.section_rho_deg
            if d.mean_rho_deg is not None:
                v["data_only_rho_deg"] = d.mean_rho_deg
                v["data_only_rho_ci95_low_deg"], v["data_only_rho_ci95_high_deg"] = d.mean_rho_ci95_deg
    fit = est.fitted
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
            if fit.interval_method is not None:
                v["fitted_interval_method"] = fit.interval_method
            if fit.residual_noise is not None:
                v.update(noise_key_values(fit.residual_noise.to_json()["noise_terms"], "fitted_residual"))
    j = m.judged
    if j is not None:
        v["judged_against"] = j.source
        v["judged_cycle_deg"] = j.cycle_deg
        v["judged_uncertainty_deg"] = j.u_deg
    eta = eta_revolutions(est)
    if eta is not None:
        v["eta_revolutions"] = eta
    ident = est.identification
    if ident is not None:
        for name, value in zip(ident.names, ident.values):
            v[f"identified_{name}"] = value
        v["identified_residual"] = ident.residual
        st = [c for c in ident.cycles if c.stable]
        if st:
            v["identified_rho_deg"] = st[0].rho_deg
    s = est.spiral
    if s is not None:
        v.update({"fit_alpha1c_deg": math.degrees(s.alpha1c), "fit_alpha2c_deg": math.degrees(s.alpha2c),
                  "fit_lambda": s.lam, "fit_nu": s.nu})
    for prefix, pf in (("theory", est.predictions.polar_focus),
                       ("theory_exact", est.predictions.polar_focus_exact)):
        if pf is not None:
            v.update({f"{prefix}_alpha1c_deg": math.degrees(pf.alpha1c),
                      f"{prefix}_alpha2c_deg": math.degrees(pf.alpha2c),
                      f"{prefix}_lambda": pf.lam, f"{prefix}_nu": pf.nu})
    v.update(est.counters)
    if est.last_reset:
        v["last_reset"] = est.last_reset
    if est.predictions.errors:
        v["prediction_errors"] = "; ".join(est.predictions.errors)
    level, message = _describe(est, state, ex, fo, gap)
    if j is not None and j.source == "fitted" and state in ("CONVERGED", "CONVERGING", "INCONCLUSIVE"):
        unknown = est.unknown_torques
        why = (f"torques unknown ({', '.join(unknown)})" if unknown
               else "the data exclude the nominal torques' cycle")
        message += f"; judged against the fitted cycle {j.cycle_deg:.3f} deg: {why}"
    return Verdict(state, level, message, state == "CONVERGED", v)


def _describe(est: EstimatorResults, state: str, ex: Optional[ExactCycle], fo: Optional[FirstOrderCycle],
              gap: Optional[float]) -> Tuple[int, str]:
    """The verdict's level and its line for people."""
    m = est.machine
    options = est.options
    mean = est.last_mean_deg
    mean_text = f"mean rho {mean:.3f} deg" if mean is not None else "no complete revolution yet"
    gap_text = (f"; first order {fo.rho_deg:.3f} deg is {gap:+.3f} deg off the exact cycle"
                if gap is not None and fo is not None else "")
    target = ex.mean_rho_deg if ex is not None else (fo.rho_deg if fo is not None else None)
    if state == "GIMBAL_LOCK":
        level, text = ERROR, (f"gimbal lock: alpha2 within {options['gimbal_lock_margin_deg']:g} deg of "
                              f"+-90 deg at t = {m.lock_t_s:.0f} s")
    elif state == "POLAR_FOCUS":
        s = est.spiral
        way = "in" if s is not None and s.lam > 0 else "out"
        level = OK if way == "in" else WARN
        text = f"polar focus: spiralling {way}"
        if s is not None:
            text += (f" about alpha = ({math.degrees(s.alpha1c):.3f}, {math.degrees(s.alpha2c):.3f}) deg, "
                     f"lambda {s.lam:.4f}, nu {s.nu:.4f}")
    elif state == "WAITING":
        level, text = WARN, f"waiting for a full revolution ({est.revolutions} so far)"
    elif state == "CONVERGED":
        level, text = OK, f"converged: {mean_text}, exact cycle {target:.3f} deg{gap_text}"
    elif state == "CONVERGING":
        level = WARN
        text = f"converging: {mean_text}" + (f", towards {target:.3f} deg" if target is not None else "") + gap_text
        eta = eta_revolutions(est)
        if eta is not None:
            text += f"; within {options['tolerance_deg']:g} deg in about {math.ceil(eta)} revolutions"
    elif state == "INCONCLUSIVE":
        j = m.judged
        level = WARN
        text = (f"inconclusive: {mean_text} against {j.cycle_deg:.3f} deg +- {j.u_deg:.3f} deg (95%), "
                f"tolerance {options['tolerance_deg']:g} deg: the noise does not let the data decide"
                if j is not None else "inconclusive")
    elif state == "DIVERGING":
        mu = est.last_section_mu
        away = ""
        near = nearest_cycle(judged_cycles(est.predictions)[0], mu, cycle_mu, stable=False) if mu is not None else None
        if near is not None:
            away = f" at {cycle_rho_deg(near):.3f} deg"
        level, text = ERROR, f"diverging: leaving the unstable cycle{away}, {mean_text}"
    else:  # NO_CYCLE
        level, text = ERROR, f"no cycle exists: the axis heads for a pole, {mean_text}"
        if m.locked:
            text += f"; gimbal lock reached at t = {m.lock_t_s:.0f} s"
    c = est.counters
    bad = {k: c[k] for k in COUNTERS[2:] if k not in ("incomplete_revolutions", "gimbal_lock_samples") and c[k]}
    if bad:
        text += "; bad data: " + ", ".join(f"{k} {n}" for k, n in bad.items())
    if est.last_reset:
        text += f"; reset {c['resets']}x, last: {est.last_reset}"
    return level, text


def summary(est: EstimatorResults) -> Dict[str, Any]:
    """JSON-ready result (keys: docs/outputs.md)."""
    v = verdict(est)
    return {
        "verdict": v.state,
        "level": v.level,
        "message": v.message,
        "converged": v.converged,
        "revolutions": est.revolutions,
        "rho_mean_deg": est.last_mean_deg,
        "predicted": est.predictions.to_json(),
        "data_only": None if est.data_only is None else est.data_only.to_json(),
        "fitted_cycle": None if est.fitted is None else est.fitted.to_json(),
        "identified": None if est.identification is None else est.identification.to_json(),
        "polar_fit": None if est.spiral is None else est.spiral.to_json(),
        "counters": dict(est.counters),
        "last_reset": est.last_reset,
    }
