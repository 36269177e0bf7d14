"""Theory of seed 000's gyroscope (pure: numpy/scipy/math only).

* :mod:`.first_order` -- the seed's averaging: f(mu), its zeros and their stability.
* :mod:`.exact`       -- the full model's limit cycles as fixed points of the
  return map on the section sigma = const (mod 2 pi).
* :mod:`.polar`       -- section 8: the focus near the pole on a polar base.

The result types live here so that the monitor and the CLIs depend on one
small module.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, Callable, Dict, Optional, Sequence, Tuple, TypeVar, overload

__all__ = ["FirstOrderCycle", "ExactCycle", "PolarFocus", "SECTION_SIGMA", "cached_per_parameter_set",
           "predictions_json", "rho_deg_of_mu"]

_T = TypeVar("_T")

#: The Poincare section used throughout: the half-plane sigma = 0 of the
#: Earth frame (k2 = 0, k1 > 0), crossed with sigma decreasing.
SECTION_SIGMA = 0.0


@overload
def rho_deg_of_mu(mu: float) -> float: ...


@overload
def rho_deg_of_mu(mu: None) -> None: ...


def rho_deg_of_mu(mu: Optional[float]) -> Optional[float]:
    """The cone angle rho, degrees, of ``mu = cos(rho)`` (None for a fit without a fixed
    point); clamped to [-1, 1] first, because a fitted or rounded mu can land a hair outside."""
    if mu is None:
        return None
    return math.degrees(math.acos(max(-1.0, min(1.0, mu))))


def cached_per_parameter_set(maxsize: int) -> Callable[[Callable[..., Tuple[_T, ...]]], Callable[..., Tuple[_T, ...]]]:
    """An LRU cache for a cycle search keyed by its parameter set (the exact search, the
    predictions and the campaign all ask for a set's cycles). A set that cannot be hashed (e.g.
    ``base_rpy_deg`` given as a list) is computed uncached. The result is a tuple, so that no
    caller can change what the cache holds; ``cache_clear`` empties it (for benchmarks)."""

    def decorate(search: Callable[..., Tuple[_T, ...]]) -> Callable[..., Tuple[_T, ...]]:
        cached = functools.lru_cache(maxsize=maxsize)(search)

        @functools.wraps(search)
        def call(params: Any, *args: Any) -> Tuple[_T, ...]:
            try:
                hash(params)
            except TypeError:
                return search(params, *args)
            return cached(params, *args)

        call.cache_clear = cached.cache_clear  # type: ignore[attr-defined]
        return call

    return decorate


@dataclass(frozen=True)
class FirstOrderCycle:
    """A zero of the averaged rate f(mu) in (-1, 1) (seed 000, eqs. 6.1, 7.7)."""

    mu: float
    rho_deg: float
    #: df/dmu at the zero; negative means stable
    slope: float

    @property
    def stable(self) -> bool:
        return self.slope < 0.0

    def to_json(self) -> Dict[str, Any]:
        return {"mu": self.mu, "rho_deg": self.rho_deg, "slope": self.slope, "stable": self.stable}


@dataclass(frozen=True)
class ExactCycle:
    """A closed orbit of the full model: a fixed point of the return map."""

    #: mu = cos(rho) where the orbit crosses the section
    section_mu: float
    section_rho_deg: float
    #: time-weighted mean of rho over one period
    mean_rho_deg: float
    #: return time, in tau (2 pi is one sidereal day)
    period_tau: float
    #: derivative of the return map at the fixed point
    multiplier: float

    @property
    def stable(self) -> bool:
        return abs(self.multiplier) < 1.0

    def to_json(self) -> Dict[str, Any]:
        return {
            "mean_rho_deg": self.mean_rho_deg,
            "section_rho_deg": self.section_rho_deg,
            "section_mu": self.section_mu,
            "period_tau": self.period_tau,
            "multiplier": self.multiplier,
            "stable": self.stable,
        }


@dataclass(frozen=True)
class PolarFocus:
    """Section 8 of seed 000: the linearised motion near the pole, polar base."""

    alpha1c: float
    alpha2c: float
    #: decay rate in tau; > 0 is a stable focus
    lam: float
    #: angular frequency of the spiral in tau
    nu: float

    @property
    def stable(self) -> bool:
        return self.lam > 0.0

    def to_json(self) -> Dict[str, Any]:
        return {"alpha1c": self.alpha1c, "alpha2c": self.alpha2c, "lambda": self.lam, "nu": self.nu,
                "stable": self.stable}


def predictions_json(
    first_order: Sequence[FirstOrderCycle],
    exact: Optional[Sequence[ExactCycle]],
    polar_focus: Optional[PolarFocus],
    polar_focus_exact: Optional[PolarFocus],
) -> Dict[str, Any]:
    """Seed 000's predictions as every ``--json`` output carries them (``gyro_predict``
    at the top level, ``gyro_stack`` and ``gyro_monitor --bag`` under ``predicted``);
    the keys are listed in docs/outputs.md.  ``None`` stands for a part that does not
    exist (no focus off a polar base) or was not computed.
    """
    return {
        "first_order": {"cycles": [c.to_json() for c in first_order]},
        "exact": None if exact is None else {"cycles": [c.to_json() for c in exact]},
        "polar_focus": None if polar_focus is None else polar_focus.to_json(),
        "polar_focus_exact": None if polar_focus_exact is None else polar_focus_exact.to_json(),
    }
