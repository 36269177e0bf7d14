"""Fixed-step 8th-order integration of the gimbal angles, through gimbal lock.

The simulator needs the state on a uniform grid of ``samples_per_revolution``
points per 2*pi of tau, so a fixed step that divides the sample interval is
the natural scheme: no dense output, no step-size controller, no wasted
stages on rejected steps.  The tableau is the 8th-order part of Dormand &
Prince's DOP853 (Hairer, Norsett & Wanner, *Solving ODEs I*, II.5), carried
in :mod:`gyro_sim.model.dop853_tableau` and unrolled by
:mod:`gyro_sim.model.dop853`.

Gimbal angles are singular where ``cos(alpha2) = 0`` (k along the outer-ring
axis).  The integrator therefore carries the state in one of two charts
(see :class:`~gyro_sim.model.esg.EsgRhs`): the real gimbal's angles while
``|cos(alpha2)| >= CHART_ENTER`` and a virtual gimbal's whose lock lies 90
degrees away otherwise, with hysteresis.  The angles it reports are always
those of the real gimbal.
"""

from __future__ import annotations

import math
from typing import Tuple

from .dop853 import STAGES, rk8_step
from .esg import EsgParams, EsgRhs, Vec3, alpha_from_k, chart_to_zeta, k_from_alpha, zeta_to_chart

__all__ = ["AlphaIntegrator", "DEFAULT_MAX_STEP", "CHART_ENTER", "CHART_LEAVE", "STAGES", "rk8_step"]

#: Largest step in tau.  With it the error in mu stays below 1e-8 over 100
#: revolutions at torques up to 0.1 (test_integrator.py measures it).
DEFAULT_MAX_STEP = 2.0 * math.pi / 180.0
#: Enter the auxiliary chart when |cos(alpha2)| drops below this ...
CHART_ENTER = 0.3
#: ... and go back to the real gimbal's chart once it is above this.
CHART_LEAVE = 0.45

class AlphaIntegrator:
    """Owns the state (chart, angles, tau) and steps it on a fixed grid."""

    def __init__(self, params: EsgParams, alpha1: float, alpha2: float, max_step: float = DEFAULT_MAX_STEP):
        if not (math.isfinite(max_step) and max_step > 0.0):
            raise ValueError(f"max_step must be a positive finite number, got {max_step!r}")
        self.max_step = max_step
        self.rhs = EsgRhs(params)
        self._rates = (self.rhs.alpha_rate_fn(0), self.rhs.alpha_rate_fn(1))
        self._body = bool(params.mc1 or params.mc2)
        #: right-hand-side evaluations so far (integration work only)
        self.calls = 0
        self.tau = 0.0
        self.chart = 0
        self._y = (float(alpha1), float(alpha2))
        self._alpha1_real = float(alpha1)
        self.chart_switches = 0
        self._update_chart()

    # -- parameters -------------------------------------------------------
    @property
    def params(self) -> EsgParams:
        return self.rhs.params

    def set_params(self, params: EsgParams) -> None:
        """New torques take effect at the next step; the state is kept."""
        self.rhs = EsgRhs(params)
        self._rates = (self.rhs.alpha_rate_fn(0), self.rhs.alpha_rate_fn(1))
        self._body = bool(params.mc1 or params.mc2)

    # -- state ------------------------------------------------------------
    def k_zeta(self) -> Vec3:
        return chart_to_zeta(k_from_alpha(*self._y), self.chart)

    def alpha(self) -> Tuple[float, float]:
        """The real gimbal's ``(alpha1, alpha2)``, alpha1 continuous (unwrapped)."""
        if self.chart == 0:
            return self._y
        return self._alpha1_real, alpha_from_k(self.k_zeta())[1]

    def alpha_rates(self) -> Tuple[float, float]:
        """The real gimbal's angular rates (per unit tau).

        At gimbal lock alpha1's rate is unbounded: it is reported with
        ``cos(alpha2)`` limited to 1e-12, never as inf or NaN.
        """
        a1, a2 = self.alpha()
        c2 = math.cos(a2)
        if abs(c2) < 1e-12:
            a2 = math.copysign(math.pi / 2 - 1e-12, a2)
        return self._rates[0](a1, a2)

    # -- stepping ---------------------------------------------------------
    def advance(self, dtau: float) -> None:
        """Integrate forward by ``dtau`` in equal steps no longer than max_step.

        Body torques act on platform axes that turn ever faster as k nears
        the outer-ring axis (they are undefined at lock itself), so there
        the step shrinks in proportion to ``|cos(alpha2)|`` of the real
        gimbal, down to 1/100 of max_step.
        """
        if not dtau > 0.0:
            raise ValueError(f"dtau must be positive, got {dtau!r}")
        remaining = dtau
        while remaining > 0.0:
            h_max = self.max_step
            if self.chart == 1 and self._body:
                k = self.k_zeta()
                h_max *= max(0.01, math.hypot(k[1], k[2]) / CHART_ENTER)
            n = max(1, math.ceil(remaining / h_max - 1e-12))
            h = remaining / n
            self._y = rk8_step(self._rates[self.chart], self._y[0], self._y[1], h)
            self.calls += STAGES
            remaining = 0.0 if n == 1 else remaining - h
            self._update_chart()
        self.tau += dtau

    def _update_chart(self) -> None:
        if self.chart == 0:
            self._alpha1_real = self._y[0]
            if abs(math.cos(self._y[1])) < CHART_ENTER:
                k = self.k_zeta()
                self.chart = 1
                self._y = alpha_from_k(zeta_to_chart(k, 1))
                self.chart_switches += 1
        else:
            # Follow the real alpha1 on every step so that its branch stays
            # continuous however seldom the state is read.
            k = self.k_zeta()
            self._alpha1_real = alpha_from_k(k, self._alpha1_real)[0]
            if math.hypot(k[1], k[2]) > CHART_LEAVE:  # |cos alpha2| of the real gimbal
                self._y = (self._alpha1_real, alpha_from_k(k)[1])
                self.chart = 0
                self.chart_switches += 1
