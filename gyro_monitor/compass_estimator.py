"""The monitor's estimator for seed 002's gyrocompass (pure Python, no rclpy).

Fed the joint positions ``(alpha, beta)`` of ``/gyro/gimbal``, it decides
which equilibrium the compass is heading for and whether it has settled:

* the **attractor** is the stable equilibrium whose basin holds the state
  (:func:`gyro_sim.theory.compass_equilibria.end_state`: the separatrices at the
  equator, integration of the model elsewhere), found from the first sample
  of a run and re-checked on every sample: a state inside the capture
  radius of another stable equilibrium (a runtime change of ``k`` or ``h``)
  switches to that one;
* the **distance** is the angle between the spin axis and the attractor's
  spin axis, degrees.  It plays the part the cone angle rho plays for the
  gyroscope: ``instantaneous_deg()`` is the latest distance and the
  summary's ``rho_mean_deg`` its mean over the last full revolution (one
  sidereal day, ``2 pi / earth_rate`` s; ``None`` before one has passed);
* **CONVERGED** once the distance has stayed within ``tolerance_deg``
  (default 0.05) for ``hold_revolutions`` (default 3) revolutions.

States: WAITING (no sample yet), SETTLING (outside the tolerance), HOLDING
(inside, not yet for long enough), CONVERGED, NO_ATTRACTOR (no equilibrium
is asymptotically stable, e.g. ``h = 0`` or no equilibrium at all),
UNDECIDED (the integration found no end within its time limit).  Level WARN
whenever the configuration lets the compass settle south (``T > T'``, seed
002) or the attractor is south, and in NO_ATTRACTOR / UNDECIDED.

Bad data never raises: non-finite or malformed samples, duplicate stamps
and stamps going backwards are counted in ``verdict().values``; a stamp
more than ``reset_jump_samples`` sample periods earlier than the last one is
a reset (a new run: the hold and the attractor start again), a smaller step
back an out-of-order sample (dropped).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any, Deque, Dict, List, Mapping, Optional, Tuple

from gyro_sim.model.gyrocompass import compass_params
from gyro_sim.model.stepper import sample_period_s
from gyro_sim.theory.compass_equilibria import (
    EndState,
    Equilibrium,
    angular_distance,
    capture_radius,
    end_state,
    equilibria,
    prediction_dict,
)

from .params import resolve_options
from .sample_check import DUPLICATE, OUT_OF_ORDER, RESET, BadSample, read_sample, stamp_order
from .verdict import OK, WARN, MarkerCycle, Verdict

__all__ = ["GyrocompassEstimator"]


class GyrocompassEstimator:
    """Estimator (``gyro_monitor.verdict.Estimator``) for ``model: gyrocompass``."""

    def __init__(self, values: Mapping[str, Any], options: Mapping[str, Any]):
        self.set_options(options)
        self._configure(values)

    def _configure(self, values: Mapping[str, Any]) -> None:
        """The compass's parameters, their theory, and a fresh run (counters from zero)."""
        self.values = dict(values)
        self.params = compass_params(self.values)
        self._dt_ns = sample_period_s(self.values) * 1e9
        #: the theory for the configured start (``gyro_predict --json``'s gyrocompass part)
        self.predicted: Dict[str, Any] = prediction_dict(self.values)
        self._eqs = equilibria(self.params)
        self._stable = [e for e in self._eqs if e.stable]
        self._radius = capture_radius(self._eqs)
        self._day_ns = 2.0 * math.pi / self.params.earth_rate * 1e9
        self.samples = 0
        self.bad_samples = 0
        self.duplicate_stamps = 0
        self.out_of_order_stamps = 0
        self.resets = 0
        self._new_run()

    def set_options(self, options: Mapping[str, Any]) -> None:
        """The monitor's parameters (checked: ParamsError names a bad one); they act from the next sample."""
        merged = dict(getattr(self, "options", {}))
        merged.update(options)
        self.options = resolve_options(merged)
        self.tolerance_deg = float(self.options["tolerance_deg"])
        self.hold_revolutions = float(self.options["hold_revolutions"])

    def set_values(self, values: Mapping[str, Any]) -> None:
        """A new configuration of the compass (a second /gyro/config): its run starts afresh,
        with the equilibria and the prediction of the new parameters."""
        merged = dict(self.values)
        merged.update(values)
        if merged != self.values:
            self._configure(merged)

    # -- the run's state ----------------------------------------------------
    def _new_run(self) -> None:
        self._t0_ns: Optional[int] = None
        self._last_ns: Optional[int] = None
        self._pos: Optional[Tuple[float, float]] = None
        self._end: Optional[EndState] = None
        self._retry_ns = 0.0
        self._distance_deg = math.nan
        self._hold_since_ns: Optional[int] = None
        self._window: Deque[Tuple[int, float]] = deque()
        #: completed revolutions (sidereal days since the run's first sample), and the mean distance over the last
        self.revolutions = 0
        self._last_revolution_mean: Optional[float] = None

    @property
    def attractor(self) -> Optional[Equilibrium]:
        return None if self._end is None else self._end.equilibrium

    # -- Estimator ------------------------------------------------------------
    def update(self, t_ns: int, positions: Tuple[float, float]) -> bool:
        try:
            stamp, alpha, beta = read_sample(t_ns, positions, stamp_ns=True)
        except BadSample:
            self.bad_samples += 1
            return False
        t = int(stamp)
        if abs(beta) > math.pi / 2:
            self.bad_samples += 1
            return False
        order = stamp_order(self._last_ns, t, self.options["reset_jump_samples"] * self._dt_ns)
        if order == DUPLICATE:
            self.duplicate_stamps += 1
            return False
        if order == OUT_OF_ORDER:
            self.out_of_order_stamps += 1
            return False
        if order == RESET:
            # time jumped back: a replay restarted or the sim was reset
            self.resets += 1
            self._new_run()
        self.samples += 1
        if self._t0_ns is None:
            self._t0_ns = t
        self._last_ns = t
        self._pos = (alpha, beta)
        self._track_attractor(t, alpha, beta)
        att = self.attractor
        if att is None:
            self._distance_deg = math.nan
            self._hold_since_ns = None
            self._window.clear()
        else:
            d = math.degrees(angular_distance(alpha, beta, att.alpha, att.beta))
            self._distance_deg = d
            self._window.append((t, d))
            while self._window and self._window[0][0] <= t - self._day_ns:
                self._window.popleft()
            if d <= self.tolerance_deg:
                if self._hold_since_ns is None:
                    self._hold_since_ns = t
            else:
                self._hold_since_ns = None
        completed = int(self._revolutions())
        if completed > self.revolutions:
            self.revolutions = completed
            self._last_revolution_mean = self._rho_mean_deg()
        return True

    def _track_attractor(self, t: int, alpha: float, beta: float) -> None:
        for e in self._stable:
            if e is not self.attractor and angular_distance(alpha, beta, e.alpha, e.beta) < self._radius:
                self._end = EndState(e.name, e, "capture")
                self._hold_since_ns = None
                self._window.clear()
                return
        if self._end is None or (self._end.name == "undecided" and t >= self._retry_ns):
            self._end = end_state(self.params, alpha, beta, self._eqs)
            self._retry_ns = t + self._day_ns

    def _revolutions(self) -> float:
        if self._t0_ns is None or self._last_ns is None:
            return 0.0
        return (self._last_ns - self._t0_ns) / self._day_ns

    def _held_revolutions(self) -> float:
        if self._hold_since_ns is None or self._last_ns is None:
            return 0.0
        return (self._last_ns - self._hold_since_ns) / self._day_ns

    def _rho_mean_deg(self) -> Optional[float]:
        if self._revolutions() < 1.0 or not self._window:
            return None
        return sum(d for _, d in self._window) / len(self._window)

    @property
    def converged(self) -> bool:
        return self.attractor is not None and self._held_revolutions() >= self.hold_revolutions

    @property
    def state(self) -> str:
        """The verdict's state (:attr:`gyro_monitor.verdict.Estimator.state`)."""
        return self._state()

    def _state(self) -> str:
        if self._pos is None:
            return "WAITING"
        if self._end is not None and self._end.name == "undecided":
            return "UNDECIDED"
        if self.attractor is None:
            return "NO_ATTRACTOR"
        if self.converged:
            return "CONVERGED"
        if self._hold_since_ns is not None:
            return "HOLDING"
        return "SETTLING"

    def verdict(self) -> Verdict:
        state = self._state()
        att = self.attractor
        if state == "WAITING":
            message = "waiting for samples"
        elif state == "UNDECIDED":
            message = "cannot tell which equilibrium this state ends at (no capture within the integration limit)"
        elif state == "NO_ATTRACTOR":
            message = "no asymptotically stable equilibrium for these parameters: the compass cannot settle"
        else:
            assert att is not None
            where = f"{att.name} ({att.alpha_deg:.3f}, {att.beta_deg:.3f}) deg"
            if state == "CONVERGED":
                message = (f"converged to {where}: within {self.tolerance_deg:g} deg for "
                           f"{self._held_revolutions():.2f} revolutions")
            elif state == "HOLDING":
                message = (f"within {self.tolerance_deg:g} deg of {where} for {self._held_revolutions():.2f} "
                           f"of {self.hold_revolutions:g} revolutions")
            else:
                message = f"settling towards {where}: {self._distance_deg:.4f} deg away"
        level = OK
        if state in ("NO_ATTRACTOR", "UNDECIDED"):
            level = WARN
        if self.predicted["south_can_settle"]:
            level = WARN
            message += (f"; T = {self.predicted['period_north_s'] / 3600:.2f} h > T' = "
                        f"{self.predicted['critical_period_s'] / 3600:.2f} h: the compass can settle south")
            if not self.predicted["south_stable"]:
                # T > T' is the seed's low-latitude criterion (w'' << w'); say
                # when the exact classification disagrees
                south = [e.kind for e in self._eqs if e.name == "south"]
                message += (" by seed 002's criterion, but at this latitude the south equilibrium is "
                            + (south[0] if south else "absent"))
        elif att is not None and att.name == "south":
            level = WARN
            message += "; the attractor is the south equilibrium"
        values: Dict[str, Any] = {
            "state": state,
            "attractor": "none" if att is None else att.name,
            "attractor_kind": "none" if att is None else att.kind,
            "attractor_alpha_deg": math.nan if att is None else att.alpha_deg,
            "attractor_beta_deg": math.nan if att is None else att.beta_deg,
            "distance_deg": self._distance_deg,
            "tolerance_deg": self.tolerance_deg,
            "held_revolutions": self._held_revolutions(),
            "hold_revolutions": self.hold_revolutions,
            "revolutions": self._revolutions(),
            "alpha_deg": math.nan if self._pos is None else math.degrees(self._pos[0]),
            "beta_deg": math.nan if self._pos is None else math.degrees(self._pos[1]),
            "period_north_s": self._nan(self.predicted["period_north_s"]),
            "critical_period_s": self._nan(self.predicted["critical_period_s"]),
            "south_can_settle": bool(self.predicted["south_can_settle"]),
            "samples": self.samples,
            "bad_samples": self.bad_samples,
            "duplicate_stamps": self.duplicate_stamps,
            "out_of_order_stamps": self.out_of_order_stamps,
            "resets": self.resets,
        }
        return Verdict(state=state, level=level, message=message, converged=self.converged, values=values)

    @staticmethod
    def _nan(x: Optional[float]) -> float:
        return math.nan if x is None else float(x)

    def summary(self) -> Dict[str, Any]:
        """JSON-ready (keys: docs/outputs.md): the common ones plus the attractor and the data counters
        (no NaN: ``None``)."""
        v = self.verdict()
        out: Dict[str, Any] = {
            "verdict": v.state,
            "level": v.level,
            "message": v.message,
            "converged": v.converged,
            "revolutions": self._revolutions(),
            "rho_mean_deg": self._rho_mean_deg(),
            "predicted": self.predicted,
        }
        for key, value in v.values.items():
            if key in ("state", "revolutions"):
                continue
            out[key] = None if isinstance(value, float) and math.isnan(value) else value
        return out

    def instantaneous_deg(self) -> float:
        return self._distance_deg

    def last_revolution_mean_deg(self) -> Optional[float]:
        """Mean distance to the attractor over the sidereal day completed last, degrees."""
        return self._last_revolution_mean

    def spin_axis(self) -> Optional[Tuple[float, float, float]]:
        """None: the compass's axis is in the local ENU frame, not the Earth frame the markers use."""
        return None

    def marker_cycles(self) -> List[MarkerCycle]:
        return []

    def finish(self) -> None:
        """Nothing to complete: every answer is up to date after each sample."""

    def close(self) -> None:
        """Nothing runs elsewhere."""
