"""Error-controlled 8th-order integration of the gimbal angles, through gimbal lock.

The simulator needs the spin axis on a uniform grid of
``samples_per_revolution`` points per 2*pi of tau, but the dynamics are much
smoother than that grid.  Most of the motion is the Earth turning under the
gyroscope: without torques ``k`` turns about ``u`` at unit rate, ``k(tau) =
Phi_tau k(0)`` with ``Phi_s`` the rotation by ``-s`` about ``u`` (seed 000,
eq. 3.1: a rigid cone).  Each step therefore integrates the axis with that
rotation taken out, ``v(s) = Phi_-s k(t0 + s)``, whose rate is the torques'
part alone, ``v' = Phi_-s m(Phi_s v)`` (seed eq. 2.1 with 4.2 and 7.2):
small (of the order of the torques) and smooth, so a step may be long, and
exact for the rigid cone.  The rotation is put back exactly at the step's
end and at each sample.

The steps are DOP853 steps (Hairer, Norsett & Wanner, *Solving ODEs I*, II.5;
tableau in :mod:`gyro_sim.model.dop853_tableau`) sized by their embedded
5th/3rd-order error estimate, independent of the sample grid, and each
sample comes from the accepted step that contains it by DOP853's 7th-order
dense output (II.6).  Interpolation errors do not propagate; the steps'
errors do, and :data:`TOLERANCE` keeps them below the documented accuracy.

Steps never straddle a change of torques: :meth:`AlphaIntegrator.set_params`
restarts the integration at the current sample from the state it reported
there.

Within a step ``v`` is carried as two gimbal angles, singular where ``v``
lies along the gimbal's outer axis.  The integrator therefore uses one of two
charts (see :class:`~gyro_sim.model.esg.EsgRhs`): the real gimbal's angles
while its ``|cos(alpha2)| >= CHART_ENTER`` at the step's start and a virtual
gimbal's, whose lock lies 90 degrees away, otherwise, with hysteresis (back
above ``CHART_LEAVE``).  The angles it reports are always those of the real
gimbal, computed from ``k`` with alpha1 kept on a continuous branch.
"""

from __future__ import annotations

import math
from typing import Callable, Optional, Tuple

from .dop853 import DENSE_CALLS, STAGES, STEP_CALLS, dense_at, dop853_dense, dop853_step, rk8_step
from .esg import EsgParams, EsgRhs, Vec3, alpha_from_k, chart_to_zeta, gimbal_axis, k_from_alpha, zeta_to_chart

__all__ = ["AlphaIntegrator", "DEFAULT_MAX_STEP", "TOLERANCE", "CHART_ENTER", "CHART_LEAVE", "STAGES",
           "rk8_step"]

#: Largest step in tau.  The error control sizes the steps; this cap bounds
#: the error of the long steps it would allow (about 0.5 in the Moscow case),
#: dense output included, which grows as the 8th power of the step.  On
#: test_model's cases the worst error in k against the vector form (100
#: revolutions; 50 for the others) is 1.8e-10 with 0.3, 1.3e-9 with 0.4 or 0.5,
#: for 21, 16.5 and 16.3 steps per revolution in the Moscow case.
DEFAULT_MAX_STEP = 0.3
#: Absolute tolerance (rad) of the error control on both angles of ``v``.  It
#: binds where the torques are large or body torques near gimbal lock
#: (test_model's largest-torque and custom-base cases); elsewhere the cap does.
TOLERANCE = 1e-10
#: Enter the auxiliary chart when |cos(alpha2)| drops below this ...
CHART_ENTER = 0.3
#: ... and go back to the real gimbal's chart once it is above this.
CHART_LEAVE = 0.45
#: Step-size control of Hairer & Wanner's dop853: safety factor, bounds of the
#: change per step, and the stabilising (PI) exponent on the previous error.
_SAFETY, _MIN_FACTOR, _MAX_FACTOR = 0.9, 1.0 / 3.0, 6.0
_BETA = 0.04
_EXPO1 = 1.0 / 8.0 - _BETA * 0.2
#: A step this short (in tau) is accepted whatever its error estimate.  Body
#: torques are discontinuous at gimbal lock itself, and on an equatorial base
#: they drive the axis into the lock and hold it there (seed 000 Fig. 2,
#: curve 1): no step size meets the tolerance across that point, and without
#: a floor the controller would shrink the step without end.  The floor is
#: the old fixed-step integrator's shortest step near lock (1/100 of 2 pi/180).
_H_MIN = 0.01 * 2.0 * math.pi / 180.0

Rate = Callable[[float, float, float], Tuple[float, float]]


def _rotate(v: Vec3, u: Vec3, c: float, s: float) -> Vec3:
    """Rodrigues: ``v`` turned about the unit vector ``u`` by the angle whose cos and sin are ``c, s``."""
    g = (u[0] * v[0] + u[1] * v[1] + u[2] * v[2]) * (1.0 - c)
    return (v[0] * c + (u[1] * v[2] - u[2] * v[1]) * s + u[0] * g,
            v[1] * c + (u[2] * v[0] - u[0] * v[2]) * s + u[1] * g,
            v[2] * c + (u[0] * v[1] - u[1] * v[0]) * s + u[2] * g)


def _axis(alpha1: float, alpha2: float, chart: int, s: float, u: Vec3) -> Vec3:
    """``k = Phi_s v`` in zeta coordinates, ``v`` given by its angles in ``chart``."""
    v = gimbal_axis(math.sin(alpha1), math.cos(alpha1), math.sin(alpha2), math.cos(alpha2))  # per sample: no dispatch
    return _rotate(chart_to_zeta(v, chart), u, math.cos(s), -math.sin(s))


def torque_rate_fn(rhs: EsgRhs, chart: int) -> Rate:
    """``(alpha1', alpha2')`` in ``chart`` of ``v = Phi_-s k`` at time ``s`` into a step.

    ``v' = Phi_-s m(Phi_s v)`` with ``m = w + u x k`` the torques' part of
    the spin rate ``w`` (:meth:`EsgRhs.spin_rate_fn`), projected on the
    chart's gimbal axes as in seed eq. (7.1) (:meth:`EsgRhs.alpha_rate_fn`).
    """
    w = rhs.spin_rate_fn()
    u = rhs.u
    u1, u2, u3 = u
    sin, cos, rotate, axis = math.sin, math.cos, _rotate, gimbal_axis

    def rate(s: float, alpha1: float, alpha2: float) -> Tuple[float, float]:
        s1, c1 = sin(alpha1), cos(alpha1)
        s2, c2 = sin(alpha2), cos(alpha2)
        if chart == 0:
            v1, v2, v3 = axis(s1, c1, s2, c2)
        else:  # chart coordinates (k3, k1, k2) of zeta
            v3, v1, v2 = axis(s1, c1, s2, c2)
        cs, sn = cos(s), sin(s)
        k1, k2, k3 = rotate((v1, v2, v3), u, cs, -sn)  # k = Phi_s v
        w1, w2, w3 = w(k1, k2, k3)
        # v' = Phi_-s m for the torques' part m = w + u x k
        z1, z2, z3 = rotate((w1 + u2 * k3 - u3 * k2, w2 + u3 * k1 - u1 * k3, w3 + u1 * k2 - u2 * k1), u, cs, sn)
        if chart == 0:
            r1, r2, r3 = z1, z2, z3
        else:
            r1, r2, r3 = z3, z1, z2
        # x1 = (c2, s1 s2, -c1 s2), x2 = (0, c1, s1) in chart coordinates
        return -(r2 * c1 + r3 * s1) / c2, r1 * c2 + r2 * s1 * s2 - r3 * c1 * s2

    return rate


class AlphaIntegrator:
    """Owns the state (spin axis, tau, chart) and advances it to any later tau.

    ``calls`` counts every right-hand-side evaluation, rejected steps and
    dense output included.
    """

    def __init__(self, params: EsgParams, alpha1: float, alpha2: float, max_step: float = DEFAULT_MAX_STEP,
                 *, tolerance: float = TOLERANCE):
        if not (math.isfinite(max_step) and max_step > 0.0):
            raise ValueError(f"max_step must be a positive finite number, got {max_step!r}")
        if not (math.isfinite(tolerance) and tolerance > 0.0):
            raise ValueError(f"tolerance must be a positive finite number, got {tolerance!r}")
        self.max_step = max_step
        self.tolerance = tolerance
        self._set_rhs(params)
        #: right-hand-side evaluations so far (integration work only)
        self.calls = 0
        #: accepted steps so far, and rejected ones
        self.steps = 0
        self.rejected = 0
        self.tau = 0.0
        #: chart of the step under way (0: the real gimbal's)
        self.chart = 0
        self.chart_switches = 0
        self._k = k_from_alpha(float(alpha1), float(alpha2))
        self._alpha1_real = float(alpha1)
        self._alpha: Optional[Tuple[float, float]] = (float(alpha1), float(alpha2))
        #: trial length of the next step, and the last accepted step's error
        self._h = max_step
        self._err_old = 1e-4
        self._restart()

    # -- parameters -------------------------------------------------------
    @property
    def params(self) -> EsgParams:
        return self.rhs.params

    def _set_rhs(self, params: EsgParams) -> None:
        self.rhs = EsgRhs(params)
        self._u = self.rhs.u
        self._rates = (torque_rate_fn(self.rhs, 0), torque_rate_fn(self.rhs, 1))
        self._alpha_rate = self.rhs.alpha_rate_fn(0)
        self._body = bool(params.mc1 or params.mc2)

    def set_params(self, params: EsgParams) -> None:
        """New torques from the current tau on; the state is kept.

        The step under way was taken with the old torques beyond tau: it is
        dropped, and the integration restarts from the state at tau (the
        one :meth:`k_zeta` reports), so no step straddles the change.  The
        same parameters again change nothing.
        """
        if params == self.rhs.params:
            return
        self._set_rhs(params)
        self._restart()

    # -- state ------------------------------------------------------------
    def k_zeta(self) -> Vec3:
        return self._k

    def alpha(self) -> Tuple[float, float]:
        """The real gimbal's ``(alpha1, alpha2)``, alpha1 continuous (unwrapped)."""
        if self._alpha is None:
            self._alpha = alpha_from_k(self._k, self._alpha1_real)
            self._alpha1_real = self._alpha[0]
        return self._alpha

    def alpha_rates(self) -> Tuple[float, float]:
        """The real gimbal's angular rates (per unit tau).

        At gimbal lock alpha1's rate is unbounded: it is reported with
        ``cos(alpha2)`` limited to 1e-12, never as inf or NaN.
        """
        a1, a2 = self.alpha()
        c2 = math.cos(a2)
        if abs(c2) < 1e-12:
            a2 = math.copysign(math.pi / 2 - 1e-12, a2)
        return self._alpha_rate(a1, a2)

    # -- stepping ---------------------------------------------------------
    def advance(self, dtau: float) -> None:
        """Integrate forward by ``dtau``: steps as the error control sizes them,
        then the state at the new tau from the dense output of the step that
        contains it."""
        if not dtau > 0.0:
            raise ValueError(f"dtau must be positive, got {dtau!r}")
        # Time within the step under way, not absolute tau: a sum of ~600 in
        # tau loses 1e-13 per addition, a phase error that would add up over
        # the steps; offsets below max_step keep it at 1e-17.
        s = self._s + dtau
        while s > self._hs:
            s -= self._hs
            self._next_step()
        self._s = s
        ya, hs = self._ya, self._hs
        if self._dense is None:
            f = self._rates[self.chart]
            fb = f(hs, *self._yb)
            self._dense = dop853_dense(f, 0.0, ya[0], ya[1], hs, self._yb[0], self._yb[1], self._P, self._Q,
                                       *fb)
            self.calls += 1 + DENSE_CALLS
        self._k = _axis(*dense_at(ya[0], ya[1], self._dense, s / hs), self.chart, s, self._u)
        self.tau += dtau
        self._alpha = None

    def _restart(self) -> None:
        """Make the current state (at tau) the end of an empty step: the next
        step starts there."""
        self._s = self._hs = 0.0
        self._k_end = self._k
        self._dense: Optional[tuple] = None

    def _next_step(self) -> None:
        """Move to the end of the current step (chart decision there) and take the next one."""
        self._k = k = self._k_end
        self._alpha = None
        a1, a2 = self.alpha()  # keeps alpha1's branch at every step's end
        r = math.hypot(k[1], k[2])  # |cos(alpha2)| of the real gimbal
        if self.chart == 0 and r < CHART_ENTER or self.chart == 1 and r > CHART_LEAVE:
            self.chart = 1 - self.chart
            self.chart_switches += 1
        c = self.chart
        y0, y1 = (a1, a2) if c == 0 else alpha_from_k(zeta_to_chart(k, 1))
        f = self._rates[c]
        p0, q0 = f(0.0, y0, y1)
        self.calls += 1
        cap = self.max_step
        if c == 1 and self._body:
            # Body torques act on platform axes that turn ever faster as k
            # nears the outer-ring axis (they are undefined at lock itself):
            # there the step is also held in proportion to the real gimbal's
            # |cos(alpha2)|, down to 1/100 of max_step.
            cap *= max(0.01, r / CHART_ENTER)
        h = min(max(self._h, _H_MIN), cap)
        rejected = False
        while True:
            n0, n1, err, P, Q = dop853_step(f, 0.0, y0, y1, h, p0, q0, self.tolerance)
            self.calls += STEP_CALLS
            if err <= 1.0 or h <= _H_MIN:
                break
            # err is NaN or inf if a stage met the singularity: shrink as far as allowed
            shrink = _SAFETY * err ** -_EXPO1 if err < math.inf else _MIN_FACTOR
            h = max(_H_MIN, h * max(_MIN_FACTOR, shrink))
            rejected = True
            self.rejected += 1
        self.steps += 1
        # dop853's stabilised controller: the previous step's error damps the growth
        grow = _SAFETY * max(err, 1e-16) ** -_EXPO1 * self._err_old ** _BETA
        self._err_old = max(err, 1e-4)
        # (err may be inf where a floor step was forced: grow is 0 then, the factor 1/3)
        self._h = h * max(_MIN_FACTOR, min(1.0 if rejected else _MAX_FACTOR, grow))
        self._hs = h
        self._ya, self._yb, self._P, self._Q, self._dense = (y0, y1), (n0, n1), P, Q, None
        self._k_end = _axis(n0, n1, c, h, self._u)
