"""One monitor session: what the live node and ``gyro_monitor --bag`` both run (pure).

A session takes the simulator's configuration (the YAML text of
``/gyro/config``) and its samples (stamp and joint positions) in the order
they arrive, and keeps

* the configuration: the simulator's parameters from ``/gyro/config``,
  overridden by simulator parameters given to the monitor itself; a new
  model makes a new estimator, a new parameter set of the same model goes
  to :meth:`~gyro_monitor.verdict.Estimator.set_values`;
* the samples that arrive before any configuration, replayed into the
  estimator once one is known (``pending_limit`` of them at most: the live
  node keeps what its queue would have kept; offline, everything);
* the estimator, fed one sample at a time;
* the outputs, handed to an :class:`Outputs`: a cone angle per sample taken,
  a revolution's mean once per revolution, the verdict after every
  revolution and configuration (and whenever the caller asks), log lines.
  Outputs that take no verdict (they override neither ``verdict`` nor
  ``converged``: an offline analysis, a campaign's run) are not handed one
  after each revolution: building it would cost the newest fit's noise
  terms each time, for a verdict that only the end of the data needs.

Gaps (samples missing between two that arrived, the estimator's ``gaps``
and ``missing_samples``) mean different things live and offline.  Live
(``gaps_are_errors``), the stack promises that nothing is lost, so a gap is
a fault: the verdict's level becomes ERROR and its message says so, whatever
the state.  Offline, a bag salvaged after a crash may have gaps by
construction; the estimator already skips revolutions with gaps, and the
verdict keeps its own level (the gaps are in its key/values and message).

The node turns these outputs into messages; the offline analysis collects
them.  Because both run this one class, a live run and its bag give the
same verdict.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import replace
from typing import Any, Callable, Deque, Dict, Mapping, Optional, Sequence, Tuple

import yaml

from gyro_sim.errors import GyroSimError, ParamsError
from gyro_sim.params import SIM_NODE, SIM_PARAMS, load_yaml, node_section, resolve

from .estimators import JOINTS, make_estimator
from .params import resolve_options
from .verdict import ERROR, Estimator, Verdict

__all__ = ["MonitorSession", "Outputs", "parse_config", "positions_of", "sim_overrides"]

_SIM_SPECS = {s.name: s for s in SIM_PARAMS}
Sample = Tuple[int, Tuple[float, ...]]


def parse_config(text: str) -> Dict[str, Any]:
    """The simulator's parameters from a /gyro/config YAML (a ROS params file for node gyro_sim)."""
    try:
        doc = load_yaml(text)
    except yaml.YAMLError as exc:
        raise GyroSimError(f"/gyro/config is not valid YAML: {str(exc).splitlines()[0]}") from None
    values = node_section(doc, SIM_NODE, "/gyro/config")
    return {k: v for k, v in values.items() if k in _SIM_SPECS}


def sim_overrides(params: Mapping[str, Any]) -> Dict[str, Any]:
    """The simulator parameters among ``params`` (a monitor's own), checked and coerced;
    ParamsError names a bad one."""
    out: Dict[str, Any] = {}
    for name, value in params.items():
        spec = _SIM_SPECS.get(name)
        if spec is None:
            continue
        reason = spec.check(value)
        if reason:
            raise ParamsError(reason)
        out[name] = spec.coerce(value)
    return out


def positions_of(names: Sequence[str], positions: Sequence[float], joints: Tuple[str, ...]) -> Tuple[float, ...]:
    """The two joint positions by name (in the message's order when the names are absent)."""
    names = list(names)
    pos = list(positions)
    if names and all(j in names for j in joints) and len(pos) == len(names):
        return tuple(pos[names.index(j)] for j in joints)
    return tuple(pos[:2])


class Outputs:
    """What a session produces; the defaults do nothing (override what you publish)."""

    def cone_angle(self, t_ns: int, rad: float) -> None:
        """The instantaneous cone angle (compass: distance) of a sample the estimator took."""

    def revolution_mean(self, t_ns: int, rad: float) -> None:
        """The mean over a revolution that has just completed."""

    def verdict(self, verdict: Verdict, estimator: Estimator, t_ns: int) -> None:
        """The verdict now; ``t_ns`` is the last sample's stamp taken (0 before any)."""

    def converged(self, flag: bool, verdict: Verdict) -> None:
        """The convergence flag changed (and at the first verdict)."""

    def processed(self, t_ns: int) -> None:
        """The estimator is done with the sample stamped ``t_ns`` (taken or refused): a node acknowledges it."""

    def log(self, level: str, text: str) -> None:
        """``level``: info, warning or error."""


class MonitorSession:
    """Configuration, pending samples, estimator and outputs of one monitor (see the module)."""

    def __init__(self, options: Mapping[str, Any], own_values: Optional[Mapping[str, Any]] = None,
                 outputs: Optional[Outputs] = None, pending_limit: Optional[int] = None,
                 observe: Optional[Callable[[int, Tuple[float, ...], Estimator], None]] = None,
                 strict: bool = False, background_ok: bool = False, gaps_are_errors: bool = False,
                 fit_lag: Optional[int] = None):
        """``options``: the monitor's parameters; ``own_values``: simulator parameters that
        override the configuration's; ``observe(t_ns, positions, estimator)``: called after
        every sample the estimator took; ``strict``: a configuration that cannot be used
        raises (GyroSimError) instead of being logged and ignored (offline, it is the bag's
        fault; live, the next one may be good); ``background_ok``: the estimator may refit its
        fitted cycle on another core (a live node; offline it refits in line, the same every time),
        ``fit_lag`` revolutions behind in lockstep if given (:mod:`gyro_monitor.background`);
        ``gaps_are_errors``: a gap makes the verdict ERROR (live; see the module)."""
        self.options: Dict[str, Any] = resolve_options(options)
        self.own_values: Dict[str, Any] = sim_overrides(own_values or {})
        self.outputs = outputs or Outputs()
        #: whether the outputs do anything with a verdict: building one after every revolution
        #: costs the newest fit's noise terms (a fifth of a refit), which an offline analysis or a
        #: campaign's run that reads only the end would pay once a revolution for nothing
        self._takes_verdicts = (type(self.outputs).verdict is not Outputs.verdict
                                or type(self.outputs).converged is not Outputs.converged)
        self.observe = observe
        self.strict = strict
        self.background_ok = background_ok
        self.fit_lag = fit_lag
        self.gaps_are_errors = gaps_are_errors
        self.estimator: Optional[Estimator] = None
        self.values: Optional[Dict[str, Any]] = None
        self.samples_received = 0
        #: samples that came before any configuration and did not fit in the pending buffer
        self.dropped_before_config = 0
        self.last_ns = 0
        self._pending: Deque[Sample] = deque(maxlen=pending_limit)
        self._revolutions = 0
        self._converged: Optional[bool] = None

    @property
    def joints(self) -> Tuple[str, ...]:
        model = self.values["model"] if self.values else "esg"
        return JOINTS.get(model, JOINTS["esg"])

    # -- configuration ----------------------------------------------------
    def on_config(self, text: str, source: str = "from /gyro/config") -> bool:
        """A /gyro/config message; False (and an error line) if it cannot be used."""
        try:
            values = parse_config(text)
            values.update(self.own_values)
            values = resolve(values)
        except GyroSimError as exc:
            if self.strict:
                raise
            self.outputs.log("error", f"ignoring /gyro/config: {exc}")
            return False
        return self.configure(values, source)

    def configure_defaults(self) -> bool:
        """No configuration came: the simulator's defaults and this monitor's own overrides."""
        return self.configure(resolve(dict(self.own_values)), "from defaults and own parameters")

    def configure(self, values: Dict[str, Any], source: str) -> bool:
        old = self.values
        if self.estimator is not None and old is not None and old["model"] == values["model"]:
            if values != old:
                self.estimator.set_values(values)
                self.outputs.log("info", "configuration changed: " + ", ".join(
                    f"{k}={values[k]}" for k in values if values[k] != old.get(k)))
        else:
            t0 = time.monotonic()
            try:
                if self.estimator is not None:
                    self.estimator.close()
                self.estimator = make_estimator(values, self.options, self.background_ok, self.fit_lag)
            except (ValueError, GyroSimError) as exc:
                if self.strict:
                    raise GyroSimError(f"cannot monitor this configuration: {exc}") from None
                self.outputs.log("error", f"cannot monitor this configuration: {exc}")
                return False
            self._revolutions = 0
            self.outputs.log("info", f"monitoring the {values['model']} model {source} "
                                     f"(predictions in {time.monotonic() - t0:.1f} s)")
        self.values = values
        while self._pending:
            self._take(*self._pending.popleft())
        self.publish_verdict()
        return True

    def set_options(self, changed: Mapping[str, Any]) -> None:
        """Monitor parameters changed at runtime: they act from the next sample."""
        merged = dict(self.options)
        merged.update(changed)
        self.options = resolve_options(merged)
        if self.estimator is not None:
            self.estimator.set_options(self.options)

    # -- samples ----------------------------------------------------------
    def on_sample(self, t_ns: int, names: Sequence[str], positions: Sequence[float]) -> None:
        """One /gyro/gimbal sample: its stamp, joint names and positions."""
        self.samples_received += 1
        sample = (t_ns, positions_of(names, positions, self.joints))
        if self.estimator is None:
            if self._pending.maxlen is not None and len(self._pending) == self._pending.maxlen:
                self.dropped_before_config += 1
            self._pending.append(sample)
            return
        self._take(*sample)

    def _take(self, t_ns: int, positions: Tuple[float, ...]) -> None:
        est = self.estimator
        assert est is not None
        if est.update(t_ns, positions):  # type: ignore[arg-type]
            self.last_ns = t_ns
            self.outputs.cone_angle(t_ns, math.radians(est.instantaneous_deg()))
            if self.observe is not None:
                self.observe(t_ns, positions, est)
        if est.revolutions != self._revolutions:
            self._revolutions = est.revolutions
            mean = est.last_revolution_mean_deg()
            if mean is not None:
                self.outputs.revolution_mean(self.last_ns, math.radians(mean))
            if self._takes_verdicts:
                self.publish_verdict()
        self.outputs.processed(t_ns)

    # -- results ----------------------------------------------------------
    def publish_verdict(self) -> Optional[Verdict]:
        """Hand the current verdict to the outputs (None before a configuration)."""
        est = self.estimator
        if est is None:
            return None
        verdict = self._judged(est.verdict())
        if verdict.converged != self._converged:
            self._converged = verdict.converged
            self.outputs.converged(verdict.converged, verdict)
        self.outputs.verdict(verdict, est, self.last_ns)
        return verdict

    def finish(self) -> Optional[Verdict]:
        """The data have ended: the estimator's last answers (a final fit of every sample), then the verdict."""
        if self.estimator is None:
            return None
        self.estimator.finish()
        return self.publish_verdict()

    def close(self) -> None:
        """Stop the estimator's worker, if any."""
        if self.estimator is not None:
            self.estimator.close()

    def _judged(self, verdict: Verdict) -> Verdict:
        """Live, a gap is an error whatever the state (see the module), unless the simulator's
        sensor model drops samples on purpose (``drop_probability`` > 0: those holes are the data)."""
        gaps = int(verdict.values.get("gaps", 0) or 0)
        dropping = bool(self.values) and float(self.values.get("drop_probability", 0.0) or 0.0) > 0.0
        if not self.gaps_are_errors or gaps == 0 or dropping:
            return verdict
        missing = int(verdict.values.get("missing_samples", 0) or 0)
        return replace(verdict, level=ERROR,
                       message=f"samples lost: {missing} missing in {gaps} gap(s); {verdict.message}")

    def summary(self) -> Dict[str, Any]:
        """The estimator's summary and its verdict's key/values (GyroSimError before a configuration)."""
        if self.estimator is None:
            raise GyroSimError("no configuration: the simulator's parameters are unknown")
        out = self.estimator.summary()
        out["values"] = self.estimator.verdict().values
        return out
