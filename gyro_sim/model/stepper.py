"""One interface over both models, for the simulator node and offline runs.

A *stepper* owns a model's state and advances it on the sample grid; the
node only turns its numbers into messages.  Time is in seconds here (the
messages' unit); the gyroscope model converts to tau = U t itself.
"""

from __future__ import annotations

import math
from typing import Any, Dict, Mapping, Protocol, Tuple

from .esg import EsgParams, Vec3, alpha_from_k, k_from_rho_sigma, mat_t_vec, mat_vec
from .integrator import AlphaIntegrator

__all__ = ["Stepper", "EsgStepper", "make_stepper", "esg_params", "sample_period_s", "sample_stamp_ns"]

class Stepper(Protocol):
    joint_names: Tuple[str, str]
    #: frame of :meth:`spin_axis`
    frame_id: str

    def advance(self, dt_s: float) -> None: ...
    def positions(self) -> Tuple[float, float]: ...
    def velocities(self) -> Tuple[float, float]: ...
    def spin_axis(self) -> Vec3: ...
    def set_values(self, values: Mapping[str, Any]) -> None: ...
    @property
    def calls(self) -> int: ...


def sample_period_s(values: Mapping[str, Any]) -> float:
    """Seconds between samples: ``samples_per_revolution`` per 2 pi of tau."""
    return 2.0 * math.pi / (values["earth_rate"] * values["samples_per_revolution"])


def sample_stamp_ns(i: int, dt_s: float) -> int:
    """Sim time of sample ``i`` (the first is ``i = 1``: no stamp is ever zero)."""
    return int(round(i * dt_s * 1e9))


def esg_params(values: Mapping[str, Any]) -> EsgParams:
    return EsgParams(
        latitude_deg=values["latitude_deg"],
        base=values["base"],
        base_rpy_deg=tuple(values["base_rpy_deg"]),
        m11=values["m11"], m12=values["m12"], m21=values["m21"], m22=values["m22"],
        mc1=values["mc1"], mc2=values["mc2"],
    )


class EsgStepper:
    """Seed 000's gyroscope: gimbal angles ``alpha1, alpha2``; spin axis in the Earth frame."""

    joint_names = ("alpha1", "alpha2")
    #: the Earth frame xi at the site: z along Earth's axis, x in the
    #: meridian plane pointing away from the axis
    frame_id = "earth"

    def __init__(self, values: Mapping[str, Any]):
        self.values: Dict[str, Any] = dict(values)
        self.earth_rate = float(values["earth_rate"])
        params = esg_params(values)
        k_xi = k_from_rho_sigma(math.radians(values["rho0_deg"]), math.radians(values["sigma0_deg"]))
        alpha = alpha_from_k(mat_vec(params.matrix, k_xi))
        self.integrator = AlphaIntegrator(params, *alpha, max_step=values["max_step"])
        #: S (k_zeta = S k_xi), kept: spin_axis() runs once per sample
        self._matrix = params.matrix

    @property
    def params(self) -> EsgParams:
        return self.integrator.params

    @property
    def calls(self) -> int:
        return self.integrator.calls

    def advance(self, dt_s: float) -> None:
        self.integrator.advance(dt_s * self.earth_rate)

    def advance_tau(self, dtau: float) -> None:
        self.integrator.advance(dtau)

    def positions(self) -> Tuple[float, float]:
        return self.integrator.alpha()

    def velocities(self) -> Tuple[float, float]:
        d1, d2 = self.integrator.alpha_rates()
        return d1 * self.earth_rate, d2 * self.earth_rate

    def spin_axis(self) -> Vec3:
        return mat_t_vec(self._matrix, self.integrator.k_zeta())

    def set_values(self, values: Mapping[str, Any]) -> None:
        """Runtime changes (torques); they act from the current sample on.

        The integrator restarts here only if the model's parameters really
        changed (not for ``real_time_factor`` alone).
        """
        self.values.update(values)
        params = esg_params(self.values)
        self.integrator.set_params(params)
        self._matrix = params.matrix


def make_stepper(values: Mapping[str, Any]) -> Stepper:
    """The stepper for ``values['model']`` from a full, checked parameter set."""
    model = values["model"]
    if model == "esg":
        return EsgStepper(values)
    if model == "gyrocompass":
        from .gyrocompass import GyrocompassStepper

        return GyrocompassStepper(values)
    raise ValueError(f"unknown model {model!r}")
