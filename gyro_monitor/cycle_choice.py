"""Which predicted cycle a run is judged by: the cycles to judge against, and the nearest one (pure).

Exact cycles (:class:`~gyro_sim.theory.ExactCycle`) and first-order ones
(:class:`~gyro_sim.theory.FirstOrderCycle`) name their section value and mean cone angle
differently; :func:`cycle_mu` and :func:`cycle_rho_deg` read either.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Optional, Protocol, Tuple, TypeVar

from gyro_sim.theory import ExactCycle

from .predictions import Predictions

__all__ = ["nearest_cycle", "cycle_mu", "cycle_rho_deg", "judged_cycles", "fitted_cycles", "FittedTarget"]

_C = TypeVar("_C")


def nearest_cycle(cycles: Iterable[_C], near: Optional[float], where: Callable[[_C], float],
                  stable: bool = True) -> Optional[_C]:
    """Of the stable cycles (unstable ones with ``stable=False``), the one whose ``where(c)`` is
    nearest ``near``; the first of them when ``near`` is None; None when there is none."""
    candidates = [c for c in cycles if bool(getattr(c, "stable")) == stable]
    if not candidates:
        return None
    if near is None:
        return candidates[0]
    return min(candidates, key=lambda c: abs(where(c) - near))


def cycle_mu(c: Any) -> float:
    """The cycle's section value mu = cos(rho) (an exact cycle's at the section)."""
    return c.section_mu if isinstance(c, ExactCycle) else c.mu


def cycle_rho_deg(c: Any) -> float:
    """The cycle's mean cone angle over a revolution, degrees (first order: its constant rho)."""
    return c.mean_rho_deg if isinstance(c, ExactCycle) else c.rho_deg


def judged_cycles(p: Predictions) -> Tuple[Tuple[Any, ...], Optional[str]]:
    """Cycles to judge against and their source: the exact ones, else (exact theory
    missing) the first-order ones; ``((), None)`` without any theory."""
    if p.exact is not None:
        return p.exact, "exact"
    if not any(e.startswith("first order") for e in p.errors):
        return p.first_order, "first order"
    return (), None


@dataclass(frozen=True)
class FittedTarget:
    """The fitted cycle as a cycle to judge against (read by :func:`cycle_mu`, :func:`cycle_rho_deg`)."""

    mu: float
    rho_deg: float
    stable: bool = True


class FitResult(Protocol):
    """What :func:`fitted_cycles` reads of a :class:`~gyro_monitor.cycle_fit.FittedCycle` (the fit
    chooses its own cycle with :func:`nearest_cycle`, so this module does not import it)."""

    status: str
    mean_rho_deg: Optional[float]
    section_rho_deg: Optional[float]


def fitted_cycles(fit: Optional[FitResult]) -> Tuple[Tuple[Any, ...], Optional[str]]:
    """Where some torques are unknown the nominal cycle means nothing: the fitted cycle is the
    one cycle to judge against, once the fit has one; ``((), None)`` (no theory yet) before."""
    if fit is None or fit.status != "ok" or fit.mean_rho_deg is None or fit.section_rho_deg is None:
        return (), None
    return (FittedTarget(math.cos(math.radians(fit.section_rho_deg)), float(fit.mean_rho_deg)),), "fitted"
