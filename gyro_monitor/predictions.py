"""The theory the monitor judges by: one facade over :mod:`gyro_sim.theory` (pure).

:func:`predict` gives the first-order cycles (seed 000, eqs. 5.1/7.7), the
full model's exact cycles and, on a polar base, the focus of section 8;
:meth:`Predictions.to_json` is the ``predicted`` object of every ``--json``
output (``gyro_predict`` prints the same).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple

from gyro_sim.errors import ModelError
from gyro_sim.model.stepper import esg_params
from gyro_sim.theory import ExactCycle, FirstOrderCycle, PolarFocus, predictions_json

__all__ = ["Predictions", "Predictor", "predict"]



@dataclass(frozen=True)
class Predictions:
    """The theory's answers for one parameter set (empty tuples: none exists)."""

    first_order: Tuple[FirstOrderCycle, ...] = ()
    exact: Optional[Tuple[ExactCycle, ...]] = None
    polar_focus: Optional[PolarFocus] = None
    #: why a part is missing (theory not importable, solver failure)
    errors: Tuple[str, ...] = ()
    #: the full model's equilibrium near the pole and its spiral rates (polar base)
    polar_focus_exact: Optional[PolarFocus] = None

    def to_json(self) -> Dict[str, Any]:
        """``predicted`` in the ``--json`` outputs: what ``gyro_predict --json`` prints
        (:func:`gyro_sim.theory.predictions_json`), plus ``errors`` when a part failed."""
        out = predictions_json(self.first_order, self.exact, self.polar_focus, self.polar_focus_exact)
        if self.errors:
            out["errors"] = list(self.errors)
        return out


#: ``predict(values, exact=...)``: the single entry point to the theory.
Predictor = Callable[..., Predictions]


def predict(values: Mapping[str, Any], exact: bool = True,
            cycles: Optional[Sequence[ExactCycle]] = None) -> Predictions:
    """First-order cycles (seed 000, eqs. 5.1/7.7), the full model's cycles and,
    on a polar base, the focus of section 8, from :mod:`gyro_sim.theory`.

    ``exact=False`` skips the (costly) return-map search: the identification
    only needs the first-order cycle of the identified torques.  ``cycles``: the
    full model's cycles of these values, already found (a campaign's batch,
    :func:`gyro_sim.theory.exact.cycles_batch`), instead of searching here.
    """
    params = esg_params(values)
    errors: List[str] = []
    first: Tuple[FirstOrderCycle, ...] = ()
    found: Optional[Tuple[ExactCycle, ...]] = None if cycles is None else tuple(cycles)
    focus: Optional[PolarFocus] = None
    focus_exact: Optional[PolarFocus] = None
    try:
        from gyro_sim.theory import first_order

        first = tuple(first_order.cycles(params))
    except Exception as exc:  # noqa: BLE001 - a monitor reports a broken theory, it does not die of it
        errors.append(f"first order: {type(exc).__name__}: {exc}")
    if exact and found is None:
        try:
            from gyro_sim.theory import exact as exact_theory

            found = tuple(exact_theory.cycles(params))
        except Exception as exc:  # noqa: BLE001
            errors.append(f"exact: {type(exc).__name__}: {exc}")
    if params.base == "polar":
        try:
            from gyro_sim.theory import polar

            focus = polar.focus(params)
            if exact:
                try:
                    focus_exact = polar.focus_exact(params)
                except ModelError:
                    pass  # torques too large for an equilibrium near the pole: none to compare with
        except Exception as exc:  # noqa: BLE001
            errors.append(f"polar focus: {type(exc).__name__}: {exc}")
    return Predictions(first, found, focus, tuple(errors), focus_exact)
