"""A rig's log as the simulator would give it: the model seen through the sensor, at irregular stamps.

For examples, tests and benchmarks of the rig-data path: the project's own stepper
(:func:`gyro_sim.model.stepper.make_stepper`) seen through its sensor model
(:class:`gyro_sim.model.sensor.SensedStepper`: noise, bias, quantisation, its own dropouts),
sampled every ``dt_s`` with a uniform jitter of ``+-jitter`` of it, ``drop`` of the samples lost
by the logger, and optionally one stop of ``gap_h`` hours starting at ``gap_start_h``.
"""

from __future__ import annotations

from typing import Any, Mapping, Optional, Tuple

import numpy as np

from gyro_sim.model.sensor import SensedStepper
from gyro_sim.model.stepper import make_stepper
from gyro_sim.params import resolve

__all__ = ["simulate_log"]


def simulate_log(values: Mapping[str, Any], hours: float, dt_s: float, *, jitter: float = 0.2,
                 drop: float = 0.0, gap_start_h: Optional[float] = None, gap_h: float = 0.0,
                 seed: int = 0) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t_s, alpha1, alpha2)`` measured (rad, on the model's branch; t from the start, s).

    ``values``: the simulator's parameters (the truth, sensor levels included); ``seed`` drives
    the stamps and the logger's drops (the sensor has its own ``noise_seed``).
    """
    full = resolve(dict(values))
    sensed = SensedStepper(make_stepper(full), full)
    rng = np.random.default_rng(seed)
    t, rows = 0.0, []
    stopped = gap_start_h is None
    while t < hours * 3600.0:
        step = dt_s * rng.uniform(1.0 - jitter, 1.0 + jitter)
        if not stopped and t > gap_start_h * 3600.0:  # the first sample after the stop's start
            step, stopped = gap_h * 3600.0, True
        sensed.advance(step)
        t += step
        m = sensed.measurement()
        if m is not None and rng.random() >= drop:
            rows.append((t, m[0], m[1]))
    t_s, a1, a2 = (np.array(c, dtype=np.float64) for c in zip(*rows))
    return t_s, a1, a2
