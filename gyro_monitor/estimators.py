"""The estimator for a model: one place that knows both (pure)."""

from __future__ import annotations

from importlib import import_module
from typing import Any, Mapping, Optional, Type

from gyro_sim.model.gyrocompass import GyrocompassStepper
from gyro_sim.model.stepper import EsgStepper

from .verdict import Estimator

__all__ = ["make_estimator", "estimator_class", "load_estimators", "ESTIMATORS", "JOINTS"]

#: the module and class of the estimator of each ``model``: imported when first used, since the
#: estimators bring scipy (about a CPU-second of a process's start) and a monitor refusing its input
#: (a damaged bag, a bad parameter) never builds one
ESTIMATORS = {"esg": ("gyro_monitor.esg_estimator", "EsgEstimator"),
              "gyrocompass": ("gyro_monitor.compass_estimator", "GyrocompassEstimator")}
#: joint names per model, in the order the estimator wants them
JOINTS = {"esg": EsgStepper.joint_names, "gyrocompass": GyrocompassStepper.joint_names}


def load_estimators() -> None:
    """Import every estimator now: a live monitor does at its start what it will need when its
    first /gyro/config comes, rather than hold up its first samples for it."""
    for module, _ in ESTIMATORS.values():
        import_module(module)


def estimator_class(model: str) -> Type[Estimator]:
    """The estimator class of ``model`` (ValueError if there is none)."""
    where = ESTIMATORS.get(model)
    if where is None:
        raise ValueError(f"unknown model {model!r}")
    return getattr(import_module(where[0]), where[1])


def make_estimator(values: Mapping[str, Any], options: Mapping[str, Any], background_ok: bool = False,
                   fit_lag: Optional[int] = None) -> Estimator:
    """The estimator for ``values['model']``: ``values`` is the simulator's full
    parameter set (from /gyro/config), ``options`` the monitor's own parameters;
    ``background_ok``: work that may run on another core (the fitted cycle) may;
    ``fit_lag``: that work in lockstep (:class:`EsgEstimator`)."""
    model = values.get("model", "esg")
    cls = estimator_class(model)
    if model == "esg":
        return cls(values, options, background_ok=background_ok, fit_lag=fit_lag)  # type: ignore[call-arg]
    return cls(values, options)
