"""The monitor's estimator for seed 000's gyroscope (pure: math/numpy/scipy, no rclpy).

:class:`EsgEstimator` takes one gimbal sample ``(alpha1, alpha2)`` at a time with its
sim-time stamp, checks it (:mod:`.sample_check`), keeps the instantaneous cone angle
(``k_zeta`` from eq. (7.4), ``k_xi = S^T k_zeta``, ``rho`` from (2.2)) and composes:

* :class:`~gyro_monitor.revolution_cutter.CrossingCutter`: revolutions cut at the Poincare
  section, each with its mean rho and that mean's standard error;
* :class:`~gyro_monitor.data_only_cycle.DataOnlyPredictor`: the model-free cycle;
* the fitted cycle (:mod:`gyro_monitor.cycle_fit`, in a worker or in-process);
* :class:`~gyro_monitor.drift_identification.DriftIdentifier`: the torques from the section returns;
* :class:`~gyro_monitor.polar_regime.PolarRegime` (polar base) and
  :class:`~gyro_monitor.polar_regime.PoleWatch`: the spiral near the pole, the early NO_CYCLE;
* :class:`~gyro_monitor.verdict_machine.ConvergenceMachine`: the verdict's state;
* :mod:`gyro_monitor.esg_report`: the verdict, its message and the JSON summary.

Predictions from the known parameters come from one function, :func:`predict`
(the theory modules), which tests may replace.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Deque, Dict, List, Mapping, Optional, Tuple

from gyro_sim.model.esg import TORQUE_NAMES
from gyro_sim.model.stepper import sample_period_s
from gyro_sim.params import SIM_PARAMS, resolve

from . import esg_report
from .background import make_fitter
from .cycle_choice import fitted_cycles, judged_cycles
from .cycle_fit import FittedCycle
from .data_only_cycle import DataOnlyPrediction, DataOnlyPredictor
from .drift_identification import DriftIdentifier, Identification
from .esg_report import COUNTERS
from .params import resolve_options
from .polar_regime import LEFT, POLAR_FOCUS, PolarRegime, PoleWatch, SpiralFit
from .predictions import Predictor, predict
from .revolution_cutter import CrossingCutter, Revolution, SectionFrame
from .sample_check import DUPLICATE, INVALID, OUT_OF_ORDER, RESET, BadSample, read_sample, stamp_order
from .verdict import MarkerCycle, Verdict
from .verdict_machine import ConvergenceMachine

__all__ = ["EsgEstimator", "Revolution", "COUNTERS"]

#: Parameters whose change makes the run a different one: reset.
_STRUCTURE = ("model", "latitude_deg", "base", "base_rpy_deg", "earth_rate", "samples_per_revolution")
_SIM_NAMES = frozenset(s.name for s in SIM_PARAMS)


@dataclass
class _Run:
    """Everything that a reset (time jumping back) starts afresh."""

    cutter: CrossingCutter
    #: the data-only (model-free) prediction, fed every sample
    data_only_predictor: DataOnlyPredictor
    identifier: DriftIdentifier
    machine: ConvergenceMachine = field(default_factory=ConvergenceMachine)
    last_ns: Optional[int] = None
    history: Deque[Revolution] = field(default_factory=lambda: deque(maxlen=1000))
    #: the last complete revolution's mean rho, the last section value and revolution length
    last_mean_deg: Optional[float] = None
    last_section_mu: Optional[float] = None
    last_duration_tau: Optional[float] = None
    #: the data-only prediction's latest answer
    data_only: Optional[DataOnlyPrediction] = None
    #: the fitted cycle's latest answer
    fitted: Optional[FittedCycle] = None
    identification: Optional[Identification] = None
    #: the polar regime (polar base only) and the early sign of heading for a pole
    polar: Optional[PolarRegime] = None
    pole_watch: PoleWatch = field(default_factory=PoleWatch)
    #: the last sample's cone angle and spin axis (Earth frame)
    rho_last: Optional[float] = None
    k_last: Optional[Tuple[float, float, float]] = None


class EsgEstimator:
    """The monitor's estimator for seed 000's gyroscope; see the module docstring.

    ``values`` is the simulator's full parameter set (as :func:`gyro_sim.params.resolve`
    returns it), ``options`` the monitor's (:data:`gyro_monitor.params.MONITOR_PARAMS`);
    ``predictor`` replaces :func:`predict` (tests hand in reference numbers).
    """

    def __init__(self, values: Mapping[str, Any], options: Optional[Mapping[str, Any]] = None,
                 predictor: Optional[Predictor] = None, background_ok: bool = False,
                 fit_lag: Optional[int] = None):
        """``background_ok``: the fitted cycle may be refitted in a worker process
        (option ``fit_mode: auto``; a live node says so, offline analysis does not);
        ``fit_lag``: that worker's lockstep lag (:class:`gyro_monitor.background.BackgroundFitter`:
        None, the newest fit it has answered with; k, the fit of k revolutions back, waited for)."""
        self.options = resolve_options(options or {})
        self._predictor: Predictor = predictor or predict
        self._background_ok = background_ok
        self._fit_lag = fit_lag
        self._fitter: Any = None
        self.counters: Dict[str, int] = {name: 0 for name in COUNTERS}
        self.last_reset: Optional[str] = None
        self._configure(values)
        self._run = self._new_run()
        self._new_chain()

    # -- configuration ----------------------------------------------------
    def _configure(self, values: Mapping[str, Any]) -> None:
        known = {k: v for k, v in values.items() if k in _SIM_NAMES}
        self.values: Dict[str, Any] = resolve(known)
        if self.values["model"] != "esg":
            raise ValueError(f"EsgEstimator needs model esg, got {self.values['model']!r}")
        self._frame = SectionFrame(self.values["base"], self.values["base_rpy_deg"])
        self.earth_rate = float(self.values["earth_rate"])
        self.dt_s = sample_period_s(self.values)
        self.dt_ns = self.dt_s * 1e9
        self.dtau = self.dt_s * self.earth_rate
        self.samples_per_revolution = int(self.values["samples_per_revolution"])
        self._apply_options()
        self.predictions = self._predictor(self.values, exact=True)
        #: torques the instrument does not know (rig data): the nominal cycle is no prediction
        self.unknown_torques = tuple(self.values.get("unknown_torques") or ())
        cycles, source = judged_cycles(self.predictions)
        #: the theory says there is no cycle at all (then NO_CYCLE needs no full revolution)
        self._no_cycle = source is not None and not cycles and not self.unknown_torques

    def _apply_options(self) -> None:
        self._lock_cos = math.sin(math.radians(self.options["gimbal_lock_margin_deg"]))
        self._hole_ns = (int(self.options["max_hole_samples"]) + 1.5) * self.dt_ns

    def _new_run(self) -> _Run:
        polar = PolarRegime(self.samples_per_revolution, self.dtau) if self.values["base"] == "polar" else None
        return _Run(CrossingCutter(self.samples_per_revolution, self.earth_rate),
                    DataOnlyPredictor(self.values, self.options), DriftIdentifier(self.values["base"], self._predictor),
                    polar=polar)

    def set_options(self, options: Mapping[str, Any]) -> None:
        """New monitor parameters (tolerance, hold, margins); take effect from the next sample."""
        merged = dict(self.options)
        merged.update(options)
        old = self.options
        self.options = resolve_options(merged)
        self._apply_options()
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
        self._run.machine.torques_changed()

    def _new_chain(self) -> None:
        """Start the section-return fits afresh (start, reset, torques changed)."""
        run = self._run
        run.data_only = None
        run.data_only_predictor = DataOnlyPredictor(self.values, self.options)
        run.fitted = None
        self._new_fitter()
        run.identifier = DriftIdentifier(self.values["base"], self._predictor)
        run.identification = None
        run.cutter.break_chain()

    def _new_fitter(self) -> None:
        """The fitted cycle's fitter for the current nominal values, on no samples yet."""
        if self._fitter is not None:
            self._fitter.close()
            self._fitter = None
        if self.options["fit_mode"] != "disabled":
            fit_options = {"tolerance_deg": self.options["tolerance_deg"],
                           "window_revolutions": self.options["fit_window_revolutions"]}
            self._fitter = make_fitter(self.options["fit_mode"], self.values, fit_options, self._background_ok,
                                       lag=self._fit_lag)

    def close(self) -> None:
        """Stop the fitted cycle's worker, if any (the estimator still answers from what it has)."""
        if self._fitter is not None:
            self._fitter.close()

    def finish(self) -> None:
        """The end of the data: a last fit of every sample (waits for a worker's answer)."""
        if self._fitter is not None and self._run.cutter.revolutions:
            fit = self._fitter.final()
            if fit is not None:
                self._run.fitted = fit

    def _reset(self, reason: str) -> None:
        self.counters["resets"] += 1
        self.last_reset = reason
        self._run = self._new_run()
        self._new_chain()

    # -- samples ----------------------------------------------------------
    def update(self, t_ns: int, positions: Tuple[float, float]) -> bool:
        """One sample: sim time in ns and ``(alpha1, alpha2)`` in rad; True if it was taken.
        Never raises on bad data."""
        c = self.counters
        c["samples_received"] += 1
        try:
            t, a1, a2 = read_sample(t_ns, positions, stamp_ns=True)
        except BadSample as bad:
            c["invalid_samples" if bad.reason == INVALID else "nan_samples"] += 1
            return False
        t_ns = int(t)
        run = self._run
        gap = False
        order = stamp_order(run.last_ns, t_ns, self.options["reset_jump_samples"] * self.dt_ns)
        if order == DUPLICATE:
            c["duplicate_stamps"] += 1
            return False
        if order == OUT_OF_ORDER:
            c["out_of_order_stamps"] += 1
            return False
        if order == RESET:
            assert run.last_ns is not None
            self._reset(f"time jumped back from {run.last_ns * 1e-9:.3f} s to {t_ns * 1e-9:.3f} s")
            run = self._run
        elif run.last_ns is not None and t_ns - run.last_ns > 1.5 * self.dt_ns:
            c["gaps"] += 1
            c["missing_samples"] += max(1, int(round((t_ns - run.last_ns) / self.dt_ns)) - 1)
            # a short hole (sensor dropouts) is interpolated over by the cubic stencils, which take
            # the samples' own times; a longer one leaves the revolution without a mean
            gap = t_ns - run.last_ns > self._hole_ns
        c["samples_used"] += 1
        run.last_ns = t_ns

        k, k1, k2, rho = self._frame.axis(a1, a2)
        run.rho_last, run.k_last = rho, k
        machine = run.machine
        if abs(math.cos(a2)) < self._lock_cos:
            c["gimbal_lock_samples"] += 1
            machine.lock(t_ns * 1e-9)
        tau = t_ns * 1e-9 * self.earth_rate
        run.data_only_predictor.add(tau, a1, a2)
        if self._fitter is not None:
            self._fitter.add(tau, a1, a2)
        if run.polar is not None:
            regime = run.polar.sample(tau, a1, a2, gap, rho, self.options["polar_rho_deg"])
            if regime == POLAR_FOCUS and not machine.locked:
                machine.state = "POLAR_FOCUS"
            elif regime == LEFT and not machine.locked:
                machine.state = "WAITING"  # until the next revolution says more
                run.polar.forget_spiral()
        if machine.state == "WAITING" and self._no_cycle and run.pole_watch.heading_for_pole(tau, k[2]):
            machine.state = "NO_CYCLE"
        rev = run.cutter.add(tau, rho, k1, k2, k[2], gap)
        if rev is not None:
            self._revolution(rev)
        return True

    def _revolution(self, rev: Revolution) -> None:
        """A revolution closed: its mean and section pair, the fits, the state."""
        run = self._run
        if not rev.complete:
            self.counters["incomplete_revolutions"] += 1
        run.history.append(rev)
        run.last_section_mu = rev.mu_end
        run.last_duration_tau = rev.duration_tau
        if rev.returns_ok:
            run.identifier.add(rev.mu_start, rev.mu_end, rev.duration_tau, self.values)
        if rev.complete:
            run.last_mean_deg = rev.mean_rho_deg
        self._refit()
        prev = run.history[-2] if len(run.history) >= 2 else None
        unknown = bool(self.unknown_torques)
        cycles, source = fitted_cycles(run.fitted) if unknown else judged_cycles(self.predictions)
        run.machine.step(rev, prev, cycles, source, run.fitted, run.data_only,
                         run.polar is not None and run.polar.active, self.options, fitted_only=unknown)

    def _refit(self) -> None:
        run = self._run
        run.data_only = run.data_only_predictor.prediction()
        if self._fitter is not None:
            self._fitter.request()
            fit = self._fitter.latest()
            if fit is not None:
                run.fitted = fit
        ident = run.identifier.identify(self.values)
        if ident is not None:
            run.identification = ident

    # -- results ----------------------------------------------------------
    @property
    def machine(self) -> ConvergenceMachine:
        """The verdict's state machine (state, hold, the latest judgement, gimbal lock)."""
        return self._run.machine

    @property
    def state(self) -> str:
        """The verdict's state (:attr:`gyro_monitor.verdict.Estimator.state`)."""
        return self._run.machine.state

    @property
    def revolutions(self) -> int:
        return self._run.cutter.revolutions

    @property
    def rho_mean_deg(self) -> Optional[float]:
        """Mean cone angle of the last complete revolution, degrees."""
        return self._run.last_mean_deg

    @property
    def last_mean_deg(self) -> Optional[float]:
        """Mean cone angle of the last complete revolution, degrees (as :attr:`rho_mean_deg`)."""
        return self._run.last_mean_deg

    @property
    def last_section_mu(self) -> Optional[float]:
        """mu = cos(rho) at the last section crossing."""
        return self._run.last_section_mu

    @property
    def last_duration_tau(self) -> Optional[float]:
        """Length of the last revolution, tau."""
        return self._run.last_duration_tau

    @property
    def rho_last(self) -> Optional[float]:
        """The last sample's cone angle, rad."""
        return self._run.rho_last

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
        polar = self._run.polar
        return None if polar is None else polar.spiral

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

    def verdict(self) -> Verdict:
        """The current verdict (:func:`gyro_monitor.esg_report.verdict`)."""
        return esg_report.verdict(self)

    def eta_revolutions(self) -> Optional[float]:
        """Revolutions left to the tolerance (:func:`gyro_monitor.esg_report.eta_revolutions`)."""
        return esg_report.eta_revolutions(self)

    def summary(self) -> Dict[str, Any]:
        """JSON-ready result (:func:`gyro_monitor.esg_report.summary`)."""
        return esg_report.summary(self)
