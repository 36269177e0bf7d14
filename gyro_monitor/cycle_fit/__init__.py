"""The limit cycle from noisy gimbal angles: a least-squares fit of the full model.

Pure (numpy/scipy, no rclpy).  The measurement model is that of a test rig::

    alpha_i(tau_j) measured = alpha_i(tau_j) of seed 000's model + b_i + noise

with white noise of unknown level, possibly quantised, samples dropped at
will (irregular times) and no velocities.  The unknowns are the torques that
the data can identify on this base, the gimbal angles at the window's first
sample, and the two biases ``b_i``.  The fitted torques' exact cycle
(:func:`gyro_sim.theory.exact.cycles`) is the answer, with 95% intervals for
its mean rho and its multiplier from the fit's covariance and the delta
method.

The parts, as a fit is split into them: :mod:`.model` (the model's angles
and their complex-step Jacobian, integrated on fixed DOP853 steps),
:mod:`.solver` (Levenberg-Marquardt), :mod:`.intervals` (the cycle of the
fitted torques, its gradient, the delta method's interval and the ETA),
:mod:`.report` (:class:`FittedCycle` and its JSON), and :mod:`.fitter`
(:class:`CycleFitter`, which composes them on a sliding window of samples).

Which torques are fitted: all six unless the caller holds some
(``fixed_torques``) or the data cannot tell them apart -- while the
column-scaled Jacobian's condition number exceeds :data:`COND_MAX` the most
collinear torque is held at its nominal value, and the result says so.  On
polar, equatorial and custom bases three revolutions identify all six
(condition numbers 80 to 300); on a polar base the body torques are the weakest,
nearly confounded with the biases (correlation ~0.98), and at epsilon = 0.01
they dominate the interval of the mean rho.

The interval: the covariance ``s^2 (J^T J)^-1`` of the fit (``s`` from the
residuals) pushed through the cycle by the delta method, with the gradient of
the cycle's mean rho and multiplier from one complex-step pass of the return
map (:func:`~.intervals.cycle_gradient`).  Over 20 seeds (moscow_stable, sigma 1e-3,
three revolutions) it covers the exact cycle as often as a 95% interval
should (test_fitted_cycle.py).

Cost is bounded by a sliding window (option ``window_revolutions``, default
10); the gimbal angles at the window's first sample are unknowns of the fit,
so nothing before the window is needed.  A refit once per revolution is
warm-started from the previous one: one model run of the window (plus a cold
start's spans of 1, 3, 9 ... revolutions the first time), a few return maps to follow the
cycle (:func:`~.intervals.track_cycle`; exact.cycles' full scan only when that fails),
and one pass for the gradient.  bench/bench_fit.py measures it: 0.09 s of
CPU at one revolution, 0.16 s median (0.3 s at most) once a 10-revolution
window at 360 samples per revolution is full, and no growth after that; a
cold fit of a full window, 0.7 s.  Results depend on the history of
refits only through their starting points, by well under 1% of a standard
deviation.
"""
from __future__ import annotations

from .fitter import COND_MAX, DEFAULT_OPTIONS, MAX_LAG1, MODEL_FLOOR_RAD, CycleFitter
from .intervals import cycle_gradient, eta_revolutions, mean_rho_deg
from .report import STATUSES, FittedCycle
from .residuals import STEP_TAU, TORQUES, FixedStepRun, model_run, spin_rate_fn
from .solver import FitError

__all__ = [
    "TORQUES",
    "STEP_TAU",
    "STATUSES",
    "DEFAULT_OPTIONS",
    "MAX_LAG1",
    "MODEL_FLOOR_RAD",
    "COND_MAX",
    "FittedCycle",
    "CycleFitter",
    "FitError",
    "spin_rate_fn",
    "FixedStepRun",
    "model_run",
    "cycle_gradient",
    "mean_rho_deg",
    "eta_revolutions",
]
