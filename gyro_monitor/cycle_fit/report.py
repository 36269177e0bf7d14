"""The fit's answer: :class:`FittedCycle`, and its JSON form (keys: docs/outputs.md, ``fitted_cycle``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from ..residual_noise import ResidualNoise, residual_noise

__all__ = ["STATUSES", "FittedCycle", "Residuals"]

STATUSES = ("ok", "not_enough_data", "no_cycle", "failed")


@dataclass(frozen=True)
class Residuals:
    """A fit's residuals as :func:`~gyro_monitor.residual_noise.residual_noise` takes them."""

    #: the samples' times, s
    t_s: np.ndarray
    #: the residuals, (n, 2): one column per angle, rad
    rad: np.ndarray
    #: the readout's known step, rad, if any
    quantization_rad: Optional[float] = None


@dataclass(frozen=True)
class FittedCycle:
    """The exact cycle of the fitted torques, with its uncertainty.

    Numbers are None unless ``status`` says they mean something: with
    ``not_enough_data`` and ``failed`` there are none; with ``no_cycle`` the
    fit itself (torques, biases, noise) is given but no cycle.
    """

    status: str
    message: str
    mean_rho_deg: Optional[float] = None
    ci95_deg: Optional[Tuple[float, float]] = None
    multiplier: Optional[float] = None
    multiplier_ci95: Optional[Tuple[float, float]] = None
    period_tau: Optional[float] = None
    section_rho_deg: Optional[float] = None
    torques: Dict[str, float] = field(default_factory=dict)
    torques_sd: Dict[str, float] = field(default_factory=dict)
    #: torques not fitted (unidentifiable here): held at their nominal value, sd 0
    fixed_torques: Tuple[str, ...] = ()
    bias_rad: Optional[Tuple[float, float]] = None
    bias_sd_rad: Optional[Tuple[float, float]] = None
    noise_rad: Optional[float] = None
    residual_rms_rad: Optional[float] = None
    residual_lag1: Optional[float] = None
    revolutions_used: float = 0.0
    samples_used: int = 0
    samples_skipped: int = 0
    #: mean rho of the measured angles (bias removed) over the last period
    rho_now_deg: Optional[float] = None
    eta_revolutions: Optional[float] = None
    iterations: int = 0
    #: how the intervals are made (walk_cov.METHOD) and their 95% quantile
    interval_method: Optional[str] = None
    interval_quantile: Optional[float] = None
    #: the cycle's 95% interval as the delta method on white residuals gives it (the interval before issue 20)
    ci95_white_deg: Optional[Tuple[float, float]] = None
    #: the fit's residuals, for :attr:`residual_noise`
    residuals: Optional[Residuals] = field(default=None, repr=False, compare=False)

    @cached_property
    def residual_noise(self) -> Optional[ResidualNoise]:
        """The residuals of each angle as an overlapping Allan deviation, and the IEEE noise terms
        (docs/noise.md); None without residuals or where they cannot be had.  Worked out when first
        asked for: the noise terms' profile likelihoods are about a quarter of a refit, and a
        monitor's refits that nobody reports on (a verdict's state, a sweep) need none of it."""
        if self.residuals is None:
            return None
        try:
            return residual_noise(self.residuals.t_s, self.residuals.rad, self.residuals.quantization_rad)
        except (ValueError, ArithmeticError):
            return None

    @property
    def torques_ci95(self) -> Dict[str, List[float]]:
        """Each torque's 95% interval: +- ``interval_quantile`` sd (a held torque: its value)."""
        q = self.interval_quantile or 0.0
        return {t: [v - q * self.torques_sd.get(t, 0.0), v + q * self.torques_sd.get(t, 0.0)]
                for t, v in self.torques.items()}

    @property
    def half_width_deg(self) -> Optional[float]:
        if self.ci95_deg is None:
            return None
        return 0.5 * (self.ci95_deg[1] - self.ci95_deg[0])

    def to_json(self) -> Dict[str, Any]:
        """Plain JSON types (None for a number there is no answer for)."""

        def pair(v: Optional[Tuple[float, float]]) -> Optional[List[float]]:
            return None if v is None else [float(v[0]), float(v[1])]

        return {
            "status": self.status,
            "message": self.message,
            "mean_rho_deg": self.mean_rho_deg,
            "ci95_deg": pair(self.ci95_deg),
            "multiplier": self.multiplier,
            "multiplier_ci95": pair(self.multiplier_ci95),
            "period_tau": self.period_tau,
            "section_rho_deg": self.section_rho_deg,
            "torques": dict(self.torques),
            "torques_sd": dict(self.torques_sd),
            "fixed_torques": list(self.fixed_torques),
            "bias_rad": pair(self.bias_rad),
            "bias_sd_rad": pair(self.bias_sd_rad),
            "noise_rad": self.noise_rad,
            "residual_rms_rad": self.residual_rms_rad,
            "residual_lag1": self.residual_lag1,
            "revolutions_used": self.revolutions_used,
            "samples_used": self.samples_used,
            "samples_skipped": self.samples_skipped,
            "rho_now_deg": self.rho_now_deg,
            "eta_revolutions": self.eta_revolutions,
            "iterations": self.iterations,
            "torques_ci95": self.torques_ci95,
            "interval_method": self.interval_method,
            "interval_quantile": self.interval_quantile,
            "ci95_white_deg": pair(self.ci95_white_deg),
            **(self.residual_noise.to_json() if self.residual_noise is not None
               else {"residual_adev": None, "noise_terms": None}),
        }

