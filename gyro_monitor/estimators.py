"""The estimator for a model: one place that knows both (pure)."""

from __future__ import annotations

from typing import Any, Mapping, Optional

from gyro_sim.model.gyrocompass import GyrocompassStepper
from gyro_sim.model.stepper import EsgStepper

from .compass_estimator import GyrocompassEstimator
from .esg_estimator import EsgEstimator
from .verdict import Estimator

__all__ = ["make_estimator", "ESTIMATORS", "JOINTS"]

#: estimator class per ``model``
ESTIMATORS = {"esg": EsgEstimator, "gyrocompass": GyrocompassEstimator}
#: joint names per model, in the order the estimator wants them
JOINTS = {"esg": EsgStepper.joint_names, "gyrocompass": GyrocompassStepper.joint_names}


def make_estimator(values: Mapping[str, Any], options: Mapping[str, Any], background_ok: bool = False,
                   fit_lag: Optional[int] = None) -> Estimator:
    """The estimator for ``values['model']``: ``values`` is the simulator's full
    parameter set (from /gyro/config), ``options`` the monitor's own parameters;
    ``background_ok``: work that may run on another core (the fitted cycle) may;
    ``fit_lag``: that work in lockstep (:class:`EsgEstimator`)."""
    model = values.get("model", "esg")
    cls = ESTIMATORS.get(model)
    if cls is None:
        raise ValueError(f"unknown model {model!r}")
    if cls is EsgEstimator:
        return EsgEstimator(values, options, background_ok=background_ok, fit_lag=fit_lag)
    return cls(values, options)
