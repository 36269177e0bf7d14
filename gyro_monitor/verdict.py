"""What every estimator reports: the verdict, and the interface the monitor node drives.

Pure Python.  The node feeds samples in and publishes :class:`Verdict`;
``gyro_monitor --bag`` and ``gyro_stack`` print :meth:`Estimator.summary`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, Mapping, Protocol, Tuple, Union

__all__ = ["OK", "WARN", "ERROR", "Verdict", "Estimator", "make_estimator"]

# diagnostic_msgs/DiagnosticStatus levels
OK, WARN, ERROR = 0, 1, 2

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


class Estimator(Protocol):
    """Fed one sample at a time; never raises on bad data (it counts it)."""

    def update(self, t_ns: int, positions: Tuple[float, float]) -> None:
        """One sample: sim time in ns and the two joint positions (rad)."""

    def verdict(self) -> Verdict:
        """The current verdict."""

    def summary(self) -> Dict[str, Any]:
        """JSON-ready result with the contract's keys: verdict, converged,
        revolutions, rho_mean_deg, predicted (plus anything else useful)."""

    def instantaneous_deg(self) -> float:
        """The last sample's instantaneous cone angle (gyroscope) or distance (compass), degrees."""


def make_estimator(values: Mapping[str, Any], options: Mapping[str, Any]) -> Estimator:
    """The estimator for ``values['model']``: ``values`` is the simulator's full
    parameter set (from /gyro/config), ``options`` the monitor's own parameters."""
    model = values.get("model", "esg")
    if model == "esg":
        from .estimator import EsgEstimator

        return EsgEstimator(values, options)
    if model == "gyrocompass":
        from .gyrocompass import GyrocompassEstimator

        return GyrocompassEstimator(values, options)
    raise ValueError(f"unknown model {model!r}")
