"""The long-period gyrocompass of seed 002 (Tokar, "Some properties of a
gyrocompass with a seventeen-hour period"), eqs. (3)-(9); conventions in
docs/model.md section 2.

A single-rotor (Sperry-type) compass: the outer ring turns about the local
vertical (azimuth ``alpha``), the case turns in the ring about a horizontal
axis (elevation ``beta`` of the spin axis), and a correcting pendulum applies
the torques (2).  Equations of motion (3), solved for the rates::

    alpha' = (k / Gamma + w' cos alpha) tan beta - w''
    beta'  = -w' sin alpha - (h / Gamma) sin beta

with ``w' = w cos(phi)`` (horizontal, northward part of Earth's rate) and
``w'' = w sin(phi)`` (vertical part).  Time is in seconds, angles in
radians, ``Gamma`` in N m s, ``k`` and ``h`` in N m.

Frames.  The seed's trihedron x0 y0 z0 is x0 west, y0 up, z0 north
(right-handed); alpha is a positive rotation about the vertical, so a
positive alpha turns the spin axis from north towards west, and beta is its
elevation above the horizon.  These signs are not read off the seed's
figure (not in the text) but follow from its equations: with ``k = h = 0``
(3) is exactly ``ds/dt = -Omega x s`` for an axis fixed in inertial space
(``test_gyrocompass_model.py`` checks it).  :meth:`GyrocompassStepper.spin_axis`
reports the axis in the local ENU frame (REP-103: x east, y north, z up),
``frame_id = "enu"``::

    s = (-cos(beta) sin(alpha), cos(beta) cos(alpha), sin(beta))

The equations are singular at ``beta = +-pi/2`` (spin axis vertical, where
the seed's reaction torque ``M_r`` of the outer ring no longer vanishes);
for ``h > 0`` the vertical repels, so runs stay away from it, and a run that
gets there anyway stops with :class:`~gyro_sim.errors.ModelError`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Dict, Mapping, Tuple

from ..errors import ModelError, ParamsError
from .esg import Vec3
from .integrator import STAGES, rk8_step

__all__ = [
    "CompassParams",
    "CompassRhs",
    "GyrocompassStepper",
    "compass_params",
    "k_from_period",
    "spin_axis_enu",
    "integrate",
    "STEP_FRACTION",
    "COS_BETA_MIN",
]

#: Substep = STEP_FRACTION / (local rate scale, 1/s).  With 0.2 the fixed-step
#: 8th-order integration stays within 1e-9 rad of solve_ivp at rtol 1e-13 on
#: the scenarios and on starts 2-10 deg from the vertical (measured ~1e-11;
#: the error reaches 1e-9 only near 0.6; test_gyrocompass_model.py).
STEP_FRACTION = 0.2
#: Stop when |cos(beta)| falls below this: the spin axis is vertical and
#: equations (3) are singular there.
COS_BETA_MIN = 1e-7


@dataclass(frozen=True)
class CompassParams:
    """Seed 002's parameters in SI units, with ``k`` already resolved."""

    gamma: float
    k: float
    h: float
    latitude_deg: float
    earth_rate: float

    def __post_init__(self) -> None:
        for name in ("gamma", "k", "h", "latitude_deg", "earth_rate"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ParamsError(f"{name} must be a finite number, got {value!r}")
        if self.gamma <= 0.0:
            raise ParamsError(f"gamma must be > 0, got {self.gamma!r}")
        if self.earth_rate <= 0.0:
            raise ParamsError(f"earth_rate must be > 0, got {self.earth_rate!r}")
        if not -90.0 <= self.latitude_deg <= 90.0:
            raise ParamsError(f"latitude_deg must be in [-90, 90], got {self.latitude_deg!r}")

    @property
    def omega_h(self) -> float:
        """``w'``: horizontal (northward) component of Earth's rate, rad/s."""
        # cos(90 deg) in floating point is 6e-17, not 0: make the pole exact
        # so that "no horizontal rate" is recognised there.
        if abs(self.latitude_deg) == 90.0:
            return 0.0
        return self.earth_rate * math.cos(math.radians(self.latitude_deg))

    @property
    def omega_v(self) -> float:
        """``w''``: vertical component of Earth's rate, rad/s (negative south of the equator)."""
        if self.latitude_deg == 0.0:
            return 0.0
        return self.earth_rate * math.sin(math.radians(self.latitude_deg))

    @property
    def kappa(self) -> float:
        """``k / Gamma``, 1/s."""
        return self.k / self.gamma

    @property
    def eta(self) -> float:
        """``h / Gamma``, 1/s: the damping rate of (7)."""
        return self.h / self.gamma


def k_from_period(period_s: float, gamma: float, latitude_deg: float, earth_rate: float) -> float:
    """``k`` that gives the undamped period ``period_s`` about north.

    Seed 002, after eq. (7): ``T = 2 pi / sqrt((Gamma w' + k) w' / Gamma)``,
    so ``k = Gamma ((2 pi / T)^2 / w' - w')``.  ``k >= 0`` needs
    ``T <= 2 pi / w'`` (the period of a compass without pendulum).
    """
    if not (math.isfinite(period_s) and period_s > 0.0):
        raise ParamsError(f"period_north_s must be a positive number, got {period_s!r}")
    w_h = CompassParams(gamma, 0.0, 0.0, latitude_deg, earth_rate).omega_h
    if w_h <= 0.0:
        raise ParamsError(f"period_north_s = {period_s!r} cannot be used at latitude {latitude_deg!r} deg: "
                          "there is no horizontal Earth rate, so no period about north")
    longest = 2.0 * math.pi / w_h
    if period_s > longest * (1.0 + 1e-12):
        raise ParamsError(f"period_north_s = {period_s!r} exceeds 2 pi / w' = {longest:.1f} s at latitude "
                          f"{latitude_deg!r} deg: k would be negative")
    return max(0.0, gamma * ((2.0 * math.pi / period_s) ** 2 / w_h - w_h))


def compass_params(values: Mapping[str, Any]) -> CompassParams:
    """:class:`CompassParams` from a parameter set (``gyro_sim.params.resolve`` output).

    ``period_north_s > 0`` sets ``k`` (then ``k`` itself must be 0: two
    sources for one number are refused rather than silently ranked).
    """
    gamma = float(values["gamma"])
    k = float(values["k"])
    period = float(values.get("period_north_s", 0.0))
    latitude_deg = float(values["latitude_deg"])
    earth_rate = float(values["earth_rate"])
    if period > 0.0:
        if k != 0.0:
            raise ParamsError(f"set either k ({k!r}) or period_north_s ({period!r}), not both")
        k = k_from_period(period, gamma, latitude_deg, earth_rate)
    return CompassParams(gamma=gamma, k=k, h=float(values["h"]), latitude_deg=latitude_deg, earth_rate=earth_rate)


def spin_axis_enu(alpha: float, beta: float) -> Vec3:
    """Unit spin axis in ENU (x east, y north, z up) for azimuth ``alpha`` (north to west) and elevation ``beta``."""
    cb = math.cos(beta)
    return (-cb * math.sin(alpha), cb * math.cos(alpha), math.sin(beta))


class CompassRhs:
    """Equations (3) as rates, their Jacobian (the linearisation (11)) and a step-size scale."""

    def __init__(self, params: CompassParams):
        self.params = params
        self._kappa = params.kappa
        self._eta = params.eta
        self._wh = params.omega_h
        self._wv = params.omega_v
        self._floor = params.earth_rate

    def rates(self, alpha: float, beta: float) -> Tuple[float, float]:
        """``(alpha', beta')`` in rad/s: seed 002 eq. (3) divided by ``Gamma cos(beta)`` and ``Gamma``."""
        return ((self._kappa + self._wh * math.cos(alpha)) * math.tan(beta) - self._wv,
                -self._wh * math.sin(alpha) - self._eta * math.sin(beta))

    def jacobian(self, alpha: float, beta: float) -> Tuple[Tuple[float, float], Tuple[float, float]]:
        """``d(alpha', beta') / d(alpha, beta)``, 1/s.

        Seed 002's perturbation equations before (11), at any latitude (its
        ``w`` is ``w'`` there; ``w''`` drops out of the derivative)::

            [[-w' sin(a) tan(b),  (k/Gamma + w' cos(a)) sec(b)^2],
             [-w' cos(a),         -(h/Gamma) cos(b)            ]]
        """
        cb = math.cos(beta)
        return ((-self._wh * math.sin(alpha) * math.tan(beta), (self._kappa + self._wh * math.cos(alpha)) / (cb * cb)),
                (-self._wh * math.cos(alpha), -self._eta * cb))

    def rate_scale(self, alpha: float, beta: float) -> float:
        """How fast the state changes here, 1/s: the speed of the point plus
        the linearisation's eigenvalue scale (sqrt|det J| + |tr J|), never
        below Earth's rate.  The substep is ``STEP_FRACTION`` over this.

        The Jacobian's norm (~k/Gamma) is no good scale: for a short-period
        compass it exceeds the real frequency sqrt(det J) by orders of
        magnitude and would waste steps.
        """
        da, db = self.rates(alpha, beta)
        (j11, j12), (j21, j22) = self.jacobian(alpha, beta)
        return abs(da) + abs(db) + math.sqrt(abs(j11 * j22 - j12 * j21)) + abs(j11 + j22) + self._floor


def integrate(rhs: CompassRhs, alpha: float, beta: float, dt_s: float,
              step_fraction: float = STEP_FRACTION) -> Tuple[float, float, int]:
    """Advance ``(alpha, beta)`` by exactly ``dt_s`` seconds with 8th-order RK steps.

    Each step is at most ``step_fraction / rhs.rate_scale`` at its start and
    the remaining time is split evenly, so the last step lands on ``dt_s``.
    Returns the new state and the number of steps taken.  Raises
    :class:`ModelError` when the spin axis reaches the vertical.
    """
    if not (math.isfinite(dt_s) and dt_s > 0.0):
        raise ValueError(f"dt_s must be a positive finite number, got {dt_s!r}")
    f = rhs.rates
    left = dt_s
    steps = 0
    while left > 0.0:
        if abs(math.cos(beta)) < COS_BETA_MIN or not (math.isfinite(alpha) and math.isfinite(beta)):
            raise ModelError(f"the spin axis reached the vertical (beta = {math.degrees(beta):.6f} deg), "
                             "where the gyrocompass equations (3) of seed 002 are singular")
        n = max(1, math.ceil(left * rhs.rate_scale(alpha, beta) / step_fraction - 1e-9))
        h = left / n
        alpha, beta = rk8_step(f, alpha, beta, h)
        left = left - h if n > 1 else 0.0
        steps += 1
    return alpha, beta, steps


class GyrocompassStepper:
    """Seed 002's compass on the sample grid: joints ``alpha, beta``; spin axis in ENU.

    ``alpha`` is reported continuous (not wrapped), like a real ring's
    encoder count; equilibria repeat every 2 pi in it.
    """

    joint_names = ("alpha", "beta")
    #: local geographic frame, REP-103 ENU: x east, y north, z up
    frame_id = "enu"

    def __init__(self, values: Mapping[str, Any]):
        self.values: Dict[str, Any] = dict(values)
        self.params = compass_params(self.values)
        self.rhs = CompassRhs(self.params)
        alpha = math.radians(float(values["alpha0_deg"]))
        beta = math.radians(float(values["beta0_deg"]))
        if abs(math.cos(beta)) < COS_BETA_MIN:
            raise ModelError(f"beta0_deg = {values['beta0_deg']!r} puts the spin axis vertical, "
                             "where the gyrocompass equations (3) of seed 002 are singular")
        self._y = (alpha, beta)
        self._steps = 0
        #: seconds integrated so far
        self.t_s = 0.0

    @property
    def calls(self) -> int:
        """Right-hand-side evaluations so far."""
        return self._steps * STAGES

    def advance(self, dt_s: float) -> None:
        alpha, beta, steps = integrate(self.rhs, self._y[0], self._y[1], dt_s)
        self._y = (alpha, beta)
        self._steps += steps
        self.t_s += dt_s

    def positions(self) -> Tuple[float, float]:
        return self._y

    def velocities(self) -> Tuple[float, float]:
        return self.rhs.rates(*self._y)

    def spin_axis(self) -> Vec3:
        return spin_axis_enu(*self._y)

    def set_values(self, values: Mapping[str, Any]) -> None:
        """Runtime changes of ``k`` and ``h``; they act from the next step, the state is kept.

        A value counts as a change only if it differs from the running one,
        so callers may pass either the changed names or the whole set.  An
        explicit new ``k`` replaces a ``k`` derived from ``period_north_s``.
        Other names are not runtime parameters of this model and are ignored.
        """
        k, h = self.params.k, self.params.h
        k_changed = "k" in values and float(values["k"]) != float(self.values.get("k", 0.0))
        if k_changed:
            k = float(values["k"])
        if "h" in values:
            h = float(values["h"])
        for name, value in (("k", k), ("h", h)):
            if not (math.isfinite(value) and value >= 0.0):
                raise ParamsError(f"{name} must be a finite number >= 0, got {value!r}")
        if k_changed:
            self.values["k"] = k
            self.values["period_north_s"] = 0.0
        self.values["h"] = h
        self.params = CompassParams(self.params.gamma, k, h, self.params.latitude_deg, self.params.earth_rate)
        self.rhs = CompassRhs(self.params)
