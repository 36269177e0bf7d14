"""What every estimator reports, and the interface both estimators implement.

Pure Python.  :class:`gyro_monitor.session.MonitorSession` drives an
:class:`Estimator` (the live node and ``gyro_monitor --bag`` alike) and
hands its :class:`Verdict` to whatever publishes or prints it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, Mapping, Optional, Protocol, Sequence, Tuple, Union

__all__ = ["Z95", "OK", "WARN", "ERROR", "LEVEL_NAMES", "Value", "Verdict", "MarkerCycle", "Estimator", "format_value",
           "SETTLED_STATES", "Held", "settled"]

#: The two-sided 95% quantile of the normal distribution: every 95% interval of the monitor uses it.
Z95 = 1.959963984540054

# diagnostic_msgs/DiagnosticStatus levels
OK, WARN, ERROR = 0, 1, 2
#: The levels by number, as people read them.
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR"}

Value = Union[float, int, str, bool]


@dataclass
class Verdict:
    #: state-machine state, e.g. WAITING, CONVERGING, CONVERGED, DIVERGING,
    #: NO_CYCLE, POLAR_FOCUS, GIMBAL_LOCK (gyroscope); the gyrocompass has its own
    state: str
    #: diagnostic level: OK, WARN or ERROR
    level: int
    #: one line for people
    message: str
    converged: bool
    #: diagnostics key/values; angles in degrees, names carry the unit
    values: Dict[str, Value] = field(default_factory=dict)


@dataclass(frozen=True)
class MarkerCycle:
    """A predicted cone for RViz / Foxglove: the circle at cone angle ``rho_deg`` about Earth's axis."""

    rho_deg: float
    #: ``exact`` (full model) or ``first_order`` (the seed's averaging)
    kind: str
    stable: bool


class Estimator(Protocol):
    """Fed one sample at a time; never raises on bad data (it counts it)."""

    #: completed revolutions of the current run
    revolutions: int

    @property
    def state(self) -> str:
        """The verdict's state alone: ``verdict().state`` without building the verdict's values
        (those include the fitted cycle's noise terms, a fifth of a refit)."""

    def update(self, t_ns: int, positions: Tuple[float, float]) -> bool:
        """One sample: sim time in ns and the two joint positions (rad).  True if it was
        taken (False: refused as bad, duplicate or out of order; counted)."""

    def set_options(self, options: Mapping[str, Any]) -> None:
        """New monitor parameters (a runtime ``ros2 param set``); they act from the next sample."""

    def set_values(self, values: Mapping[str, Any]) -> None:
        """New simulator parameters of the same model (a second /gyro/config)."""

    def verdict(self) -> Verdict:
        """The current verdict."""

    def summary(self) -> Dict[str, Any]:
        """JSON-ready result: verdict, converged, revolutions, rho_mean_deg, predicted, ..."""

    def instantaneous_deg(self) -> float:
        """The last sample's cone angle (gyroscope) or distance to the attractor (compass), degrees."""

    def last_revolution_mean_deg(self) -> Optional[float]:
        """Mean of that angle over the last completed revolution (None: none, or it had gaps)."""

    def spin_axis(self) -> Optional[Tuple[float, float, float]]:
        """The last sample's spin axis in the Earth frame (None where the model has no such frame)."""

    def marker_cycles(self) -> Sequence[MarkerCycle]:
        """The predicted cones to draw."""

    def finish(self) -> None:
        """The data have ended: bring every answer up to date (may wait for work done elsewhere)."""

    def close(self) -> None:
        """Stop whatever runs elsewhere for this estimator (a worker process)."""


def format_value(value: Any) -> str:
    """A diagnostics value as text: floats with 10 significant digits (angles stay exact to 1e-8 deg)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.10g}"
    return str(value)


#: verdicts that end a run once held (CONVERGED holds by itself); INCONCLUSIVE: the noise is
#: larger than the tolerance, which more revolutions do not change
SETTLED_STATES = ("CONVERGED", "DIVERGING", "NO_CYCLE", "GIMBAL_LOCK", "INCONCLUSIVE")


@dataclass
class Held:
    """The verdict state a run has been in, and the revolution count when it entered it."""

    state: Optional[str] = None
    since: int = 0


def settled(held: Held, state: str, revolutions: int, hold_revolutions: int) -> bool:
    """The stop rule of a run (``gyro_stack`` and every ``gyro_sweep`` point): True once the
    verdict has settled -- CONVERGED (which the estimator only reports after
    ``hold_revolutions`` in tolerance), or DIVERGING / NO_CYCLE / GIMBAL_LOCK / INCONCLUSIVE held for
    ``hold_revolutions`` revolutions.  ``held`` carries the state between calls: call it
    with the current verdict's state and the estimator's completed revolutions, at least
    once per revolution.
    """
    if state != held.state:
        held.state, held.since = state, revolutions
    return state == "CONVERGED" or (state in SETTLED_STATES and revolutions - held.since >= hold_revolutions)
