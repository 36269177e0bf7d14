"""The sensor between the simulated gyroscope and ``/gyro/gimbal``: what a test rig would measure.

A rig's ring encoders are noisy and quantised, carry a bias, and now and
then lose a sample; its gyroscope also feels torques nobody modelled.  Two
kinds of terms, therefore:

* **Measurement terms** act on the published angles only; the motion (the
  *truth*) is untouched.  For each angle ``i`` (``alpha1, alpha2``; the
  gyrocompass's ``alpha, beta``) and each sample (``w_i``, ``g_i``: the
  wandering biases below)::

      y_i = Q(alpha_i + w_i + g_i + bias_rad[i] + noise_sigma_rad[i] * z_i),   z_i ~ N(0, 1)

  with ``Q(x) = q * floor(x / q + 1/2)`` for ``quantization_rad = q > 0``
  (the identity for ``q = 0``).  ``Q`` acts on the continuous (unwrapped)
  angle that the simulator reports, so its grid is anchored at zero; the
  quantisation error is uniform on ``[-q/2, q/2]`` (standard deviation
  ``q / sqrt(12)``) once the noise or the motion spreads the angle over
  many steps.  A sample is dropped (not measured at all) with probability
  ``drop_probability``, independently of the others.
* **Wandering biases**, two more measurement terms added to ``bias_rad``
  inside ``Q``: what real readouts have, the analogues on the angle of the
  rate random walk and bias instability of IEEE Std 952-1997 and 1431-2004
  (docs/noise.md reads them off an Allan deviation):

  - ``bias_random_walk = N`` (rad/sqrt(s)): a bias ``w_i`` that starts at 0
    and does a random walk, ``w_i(t + dt) = w_i(t) + N_i sqrt(dt) z``,
    ``z ~ N(0, 1)``: its variance grows as ``N_i^2 t`` whatever the steps;
  - ``bias_instability = s`` (rad) with ``bias_correlation_s = T`` (s): a
    first-order Gauss-Markov bias ``g_i = s_i x_i`` with ``x_i`` of unit
    variance, discretised exactly over each step,
    ``x <- x e^{-dt/T} + sqrt(1 - e^{-2 dt/T}) z``, and started stationary,
    ``x ~ N(0, 1)``, when the term comes on: so ``g_i`` has variance
    ``s_i^2`` at every sample and lag correlation ``e^{-dt/T}``, whatever
    the sample interval.

  Both move from the previous sample to this one before it is measured (the
  first sample's random walk has taken one step).  Runtime changes act
  from the next sample: a new ``N`` continues the walk from where it is, a
  new ``s`` rescales the unit process (still stationary), a new ``T``
  changes its memory from the next step on.  Switching a term off (every
  level 0) removes its bias, and switching it on again starts afresh (a
  walk at 0, a Gauss-Markov process from a new stationary draw), so the
  measurement is the truth again whenever :func:`sensor_active` says so.
* **The random drift torque** acts on the gyroscope itself, so the truth
  changes: white noise ``w_j(tau)`` is added to each drift torque
  ``m_j``, ``j = 11, 12, 21, 22`` (seed 000 (Gubarenko & Kuzmenko 1993),
  eq. 4.2; dimensionless, like the torques: divided by ``H U``), with
  ``E[w_j(tau) w_k(tau')] = D delta_jk delta(tau - tau')``.  The density
  ``D = drift_noise_density`` is in (dimensionless torque)^2 per unit of
  tau = U t (one revolution, a sidereal day, is 2 pi of tau).  It is
  discretised as a torque constant over each sample interval
  ``dtau = U dt``, drawn ``N(0, D / dtau)`` independently per interval and
  torque, so that the torque's integral over any whole number of intervals
  of total length ``T`` (in tau) has variance ``D T``: a random walk of
  the integrated torque with diffusion ``D``, whatever the sample rate.
  The drawn torques go to the stepper as its torques for that interval;
  the nominal ones (the parameters) stay as they are.  Seed 002's
  gyrocompass has no drift torques: there the term does nothing.

Reproducibility: each term has its own random stream, numpy's PCG64 seeded
by ``SeedSequence(noise_seed, spawn_key=(stream,))``; a stream is drawn
only while its term is on, once per sample interval, in a fixed order (the
Gauss-Markov bias draws its stationary start first when it comes on).  So
the same seed and the same parameter history give the same samples bit
for bit, one term's setting never changes another's realisation (the
noise on a sample is the same whether or not it is dropped), and with
every term at zero nothing is drawn and every number is the bare
stepper's own.

Pure: numpy and math, no ROS.
"""

from __future__ import annotations

import math
from typing import Any, Dict, Mapping, Optional, Tuple

import numpy as np

from .esg import TORQUE_NAMES
from .stepper import Stepper

__all__ = ["SENSOR_PARAMS", "DRIFT_TORQUES", "Sensor", "SensedStepper", "sensor_active"]

#: The sensor's parameters (gyro_sim.params.SIM_PARAMS describes each).
SENSOR_PARAMS = ("noise_sigma_rad", "quantization_rad", "bias_rad", "bias_random_walk", "bias_instability",
                 "bias_correlation_s", "drop_probability", "drift_noise_density", "noise_seed", "publish_velocity")
#: The torques the random drift torque is added to: the drift torques of seed 000, eq. 4.2
#: (m11, m12, m21, m22), not the body torques mc1, mc2 of eq. 7.2.
DRIFT_TORQUES = TORQUE_NAMES[:4]

#: spawn keys of the random streams, one per term
_STREAM_NOISE, _STREAM_DROP, _STREAM_DRIFT, _STREAM_WALK, _STREAM_MARKOV = 0, 1, 2, 3, 4


def _rng(seed: int, stream: int) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(int(seed), spawn_key=(stream,))))


def _drift_on(values: Mapping[str, Any]) -> bool:
    return values.get("model", "esg") == "esg" and float(values["drift_noise_density"]) > 0.0


def sensor_active(values: Mapping[str, Any]) -> bool:
    """Whether any sensor term is on: then the measurement differs from the truth, which the
    simulator publishes beside it.  ``publish_velocity`` is not a term (it changes no number)."""
    return (any(float(v) != 0.0 for v in values["noise_sigma_rad"]) or float(values["quantization_rad"]) > 0.0
            or any(float(v) != 0.0 for v in values["bias_rad"]) or float(values["drop_probability"]) > 0.0
            or _any(values["bias_random_walk"]) or _any(values["bias_instability"]) or _drift_on(values))


def _any(levels: Any) -> bool:
    return any(float(v) != 0.0 for v in levels)


#: the sensor's levels: parameter -> attribute of :class:`Sensor` (a pair per angle, or a scalar)
_LEVELS = {"noise_sigma_rad": "sigma", "bias_rad": "bias", "bias_random_walk": "walk_density",
           "bias_instability": "instability", "quantization_rad": "step", "drop_probability": "p_drop",
           "bias_correlation_s": "correlation_s"}
_SCALAR_LEVELS = frozenset({"step", "p_drop", "correlation_s"})


class Sensor:
    """The measurement terms: truth angles in, measured angles (or a dropped sample) out."""

    sigma: Tuple[float, float]
    bias: Tuple[float, float]
    walk_density: Tuple[float, float]
    instability: Tuple[float, float]
    step: float
    p_drop: float
    correlation_s: float

    def __init__(self, values: Mapping[str, Any]):
        seed = int(values["noise_seed"])
        self._noise_rng = _rng(seed, _STREAM_NOISE)
        self._drop_rng = _rng(seed, _STREAM_DROP)
        self._walk_rng = _rng(seed, _STREAM_WALK)
        self._markov_rng = _rng(seed, _STREAM_MARKOV)
        #: the random walk's bias of each angle (rad): 0 while the term is off
        self.walk = (0.0, 0.0)
        #: the Gauss-Markov process of unit variance, ``None`` while the term is off (rad / s_i)
        self._markov: Optional[Tuple[float, float]] = None
        self.set_values(values)

    def set_values(self, values: Mapping[str, Any]) -> None:
        """New levels act from the next sample (names other than the sensor's are ignored)."""
        for name, attr in _LEVELS.items():
            if name in values:
                value = values[name]
                setattr(self, attr, float(value) if attr in _SCALAR_LEVELS else tuple(float(v) for v in value))

    def wandering_bias(self, dt_s: float) -> Tuple[float, float]:
        """The wandering biases moved on by ``dt_s`` (s): random walk plus Gauss-Markov, rad per angle.
        Draws only from the streams of the terms that are on; both 0 when neither is."""
        n1, n2 = self.walk_density
        if n1 != 0.0 or n2 != 0.0:
            root = math.sqrt(dt_s)
            z0 = self._walk_rng.standard_normal()
            z1 = self._walk_rng.standard_normal()
            self.walk = (self.walk[0] + n1 * root * z0, self.walk[1] + n2 * root * z1)
        else:
            self.walk = (0.0, 0.0)
        s1, s2 = self.instability
        if s1 != 0.0 or s2 != 0.0:
            if self._markov is None:  # stationary start
                self._markov = (self._markov_rng.standard_normal(), self._markov_rng.standard_normal())
            decay = math.exp(-dt_s / self.correlation_s)
            spread = math.sqrt(-math.expm1(-2.0 * dt_s / self.correlation_s))  # sqrt(1 - e^{-2 dt/T})
            z0 = self._markov_rng.standard_normal()
            z1 = self._markov_rng.standard_normal()
            x = (self._markov[0] * decay + spread * z0, self._markov[1] * decay + spread * z1)
            self._markov = x
            return self.walk[0] + s1 * x[0], self.walk[1] + s2 * x[1]
        self._markov = None
        return self.walk

    def measure(self, truth: Tuple[float, float], dt_s: float) -> Optional[Tuple[float, float]]:
        """This sample's measurement of ``truth``, ``dt_s`` (s) after the previous one, or ``None`` if it
        is dropped.  Call once per sample."""
        y = truth
        w = self.wandering_bias(dt_s)
        if w[0] != 0.0 or w[1] != 0.0:
            y = (y[0] + w[0], y[1] + w[1])
        if self.sigma[0] != 0.0 or self.sigma[1] != 0.0:
            # drawn before the drop decision: a sample's noise does not depend on drop_probability
            z0 = self._noise_rng.standard_normal()
            z1 = self._noise_rng.standard_normal()
            y = (y[0] + self.bias[0] + self.sigma[0] * z0, y[1] + self.bias[1] + self.sigma[1] * z1)
        elif self.bias[0] != 0.0 or self.bias[1] != 0.0:
            y = (y[0] + self.bias[0], y[1] + self.bias[1])
        if self.step > 0.0:
            q = self.step
            y = (q * math.floor(y[0] / q + 0.5), q * math.floor(y[1] / q + 0.5))
        if self.p_drop > 0.0 and self._drop_rng.random() < self.p_drop:
            return None
        return y


class SensedStepper:
    """A :class:`~gyro_sim.model.stepper.Stepper` seen through a :class:`Sensor`, with the random
    drift torque applied through the stepper's torques.

    :meth:`positions`, :meth:`velocities` and :meth:`spin_axis` are the truth;
    :meth:`measurement` is what the sensor gave for the current sample.
    """

    def __init__(self, stepper: Stepper, values: Mapping[str, Any]):
        self.stepper = stepper
        self.joint_names = stepper.joint_names
        self.frame_id = stepper.frame_id
        self.values: Dict[str, Any] = dict(values)
        self.sensor = Sensor(values)
        self._drift_rng = _rng(int(values["noise_seed"]), _STREAM_DRIFT)
        #: whether the stepper runs on drawn torques (and must get the nominal ones back)
        self._perturbed = False
        self._measured: Optional[Tuple[float, float]] = stepper.positions()

    @property
    def calls(self) -> int:
        return self.stepper.calls

    @property
    def active(self) -> bool:
        return sensor_active(self.values)

    def advance(self, dt_s: float) -> None:
        """One sample interval: the drift torque for it (if on), the step, the measurement."""
        if _drift_on(self.values):
            dtau = dt_s * float(self.values["earth_rate"])
            sd = math.sqrt(float(self.values["drift_noise_density"]) / dtau)
            self.stepper.set_values({name: float(self.values[name]) + sd * self._drift_rng.standard_normal()
                                     for name in DRIFT_TORQUES})
            self._perturbed = True
        elif self._perturbed:
            self.stepper.set_values({name: self.values[name] for name in DRIFT_TORQUES})
            self._perturbed = False
        self.stepper.advance(dt_s)
        self._measured = self.sensor.measure(self.stepper.positions(), dt_s)

    def measurement(self) -> Optional[Tuple[float, float]]:
        """The current sample's measured angles; ``None`` if the sensor dropped it."""
        return self._measured

    def positions(self) -> Tuple[float, float]:
        return self.stepper.positions()

    def velocities(self) -> Tuple[float, float]:
        return self.stepper.velocities()

    def spin_axis(self) -> Tuple[float, float, float]:
        return self.stepper.spin_axis()

    def set_values(self, values: Mapping[str, Any]) -> None:
        """Runtime changes: torques become the new nominal ones, sensor levels act from the next sample."""
        self.values.update(values)
        self.sensor.set_values(values)
        model_values = {k: v for k, v in values.items() if k not in SENSOR_PARAMS}
        if model_values:
            self.stepper.set_values(model_values)
