"""Data for the estimator tests: the simulator's sample grid, generated with the real model.

Samples come from :class:`gyro_sim.model.stepper.EsgStepper` exactly as the
simulator node publishes them (sample ``i`` at ``t = i * dt``, stamps rounded
to ns, ``dt`` = one revolution / samples_per_revolution).  Trajectories and
theory predictions are cached per scenario: the exact theory of an
equatorial base takes tens of seconds.
"""

from __future__ import annotations

import functools
from typing import Any, Dict, List, Tuple

from gyro_monitor.esg_estimator import EsgEstimator
from gyro_monitor.predictions import Predictions, predict
from gyro_sim.model.stepper import EsgStepper, sample_period_s

Sample = Tuple[int, Tuple[float, float]]


def values_key(values: Dict[str, Any]) -> Tuple:
    """A parameter set as a hashable key (for memoising per parameter set)."""
    return tuple(sorted((k, tuple(v) if isinstance(v, list) else v) for k, v in values.items()))


@functools.lru_cache(maxsize=None)
def _samples(key: Tuple, revolutions: float) -> Tuple[Sample, ...]:
    values = dict(key)
    stepper = EsgStepper(values)
    dt = sample_period_s(values)
    out: List[Sample] = []
    for i in range(1, int(round(revolutions * values["samples_per_revolution"])) + 1):
        stepper.advance(dt)
        out.append((int(round(i * dt * 1e9)), stepper.positions()))
    return tuple(out)


def samples(values: Dict[str, Any], revolutions: float) -> Tuple[Sample, ...]:
    """``(t_ns, (alpha1, alpha2))`` on the simulator's grid for ``revolutions`` of 2 pi."""
    return _samples(values_key(values), revolutions)


@functools.lru_cache(maxsize=None)
def _predicted(key: Tuple, exact: bool) -> Predictions:
    return predict(dict(key), exact=exact)


def cached_predict(values: Dict[str, Any], exact: bool = True) -> Predictions:
    """The real theory (gyro_sim.theory through :func:`predict`), memoised per parameter set."""
    return _predicted(values_key(dict(values)), exact)


def run_estimator(values: Dict[str, Any], data, options=None, every_revolution=None) -> EsgEstimator:
    """The estimator fed ``data``; the fitted cycle is off unless ``options`` ask for it (the
    state machine's tests judge against the nominal theory; test_fitted_verdict.py covers the fit)."""
    est = EsgEstimator(values, {"fit_mode": "disabled", **(options or {})}, predictor=cached_predict)
    last = 0
    for t_ns, pos in data:
        est.update(t_ns, pos)
        if every_revolution is not None and est.revolutions != last:
            last = est.revolutions
            every_revolution(est)
    return est
