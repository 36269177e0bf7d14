"""Cases for the fitted cycle's calibration: the issue-20 rig, noise from the simulator's own sensor.

A polar base at 55.8 deg latitude (Moscow) with two drift torques (m21 = m22 = 0.1),
started 24 deg off its cycle; the fit starts from nominal torques 30% off
(m21 up, m22 down).  The samples come from :class:`gyro_sim.model.sensor.SensedStepper`
(the simulator's stepper and sensor), so a wandering bias or a random drift
torque is exactly what the simulator would publish.  Used by
test/test_interval_coverage.py and bench/bench_coverage.py.
"""

from __future__ import annotations

import math
from typing import Any, Dict, Tuple

from gyro_monitor import cycle_fit as fc
from gyro_sim.model.sensor import SensedStepper
from gyro_sim.model.stepper import esg_params, make_stepper, sample_period_s
from gyro_sim.params import resolve
from gyro_sim.theory import exact

__all__ = ["NOISES", "case_values", "truth_deg", "fit_case", "covers", "torque_covers"]

SIGMA = 1e-4
#: the noise cases: sensor parameters on top of white noise ``SIGMA`` (rad) on both angles
NOISES: Dict[str, Dict[str, Any]] = {
    "white": {},
    "bias_random_walk": {"bias_random_walk": [1.9e-7, 1.9e-7]},
    "bias_instability": {"bias_instability": [1e-4, 1e-4], "bias_correlation_s": 2.0e4},
    "drift_torque": {"drift_noise_density": 1e-9},
}


def case_values(noise: str, seed: int, samples_per_revolution: int = 360) -> Dict[str, Any]:
    """The simulator's parameters of one case (``noise`` one of :data:`NOISES`).

    The white noise's sd is ``SIGMA`` at 360 samples per revolution (239 s) and
    scaled as ``sqrt(samples_per_revolution / 360)`` otherwise, so that the white
    noise carries as much information per revolution at every rate."""
    sigma = SIGMA * math.sqrt(samples_per_revolution / 360.0)
    values = dict(model="esg", latitude_deg=55.8, base="polar", m21=0.1, m22=0.1, rho0_deg=62.0,
                  samples_per_revolution=samples_per_revolution, noise_sigma_rad=[sigma, sigma],
                  noise_seed=seed, **NOISES[noise])
    return resolve(values)


def truth_deg(values: Dict[str, Any]) -> float:
    """The mean rho of the true (nominal) torques' stable cycle."""
    (cycle,) = [c for c in exact.cycles(esg_params(values)) if c.stable]
    return cycle.mean_rho_deg


def fit_case(noise: str, seed: int, revolutions: float, samples_per_revolution: int = 360
             ) -> Tuple[fc.FittedCycle, Dict[str, Any]]:
    """One run through the sensor into a :class:`CycleFitter` started 30% off; the fit and the values."""
    values = case_values(noise, seed, samples_per_revolution)
    stepper = SensedStepper(make_stepper(values), values)
    dt = sample_period_s(values)
    nominal = dict(values, m21=1.3 * values["m21"], m22=0.7 * values["m22"])
    fitter = fc.CycleFitter(nominal, {"window_revolutions": max(10.0, revolutions)})
    for i in range(int(round(revolutions * samples_per_revolution))):
        stepper.advance(dt)
        y = stepper.measurement()
        if y is not None:
            fitter.add((i + 1) * dt * values["earth_rate"], y[0], y[1])
    return fitter.refit(), values


def covers(result: fc.FittedCycle, truth: float, interval: str = "ci95_deg") -> bool:
    ci = getattr(result, interval)
    return result.status == "ok" and ci[0] <= truth <= ci[1] and math.isfinite(truth)


def torque_covers(result: fc.FittedCycle, values: Dict[str, Any]) -> Dict[str, bool]:
    """Per fitted torque of an "ok" fit: whether its 95% interval holds the true (nominal) torque."""
    if result.status != "ok":
        return {}
    return {name: low <= float(values[name]) <= high for name, (low, high) in result.torques_ci95.items()
            if name not in result.fixed_torques}
