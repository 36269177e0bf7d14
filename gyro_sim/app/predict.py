"""``gyro_predict``: theory only, for a scenario or a params file.

For seed 000's gyroscope: the first-order cycles (zeros of f, eqs. 5.1,
6.2, 7.7), the full model's closed orbits (fixed points of the return map),
the gap between the two, and on a polar base the focus of section 8.  For
the gyrocompass (seed 002) it hands over to
:mod:`gyro_sim.theory.compass_equilibria`.

``--json`` prints the keys listed in docs/outputs.md (``first_order.cycles[]``,
``exact.cycles[]``, ``polar_focus``) plus the resolved parameters under
``params``.  :func:`prediction_dict` is the same dictionary for other
front ends (the monitor, the stack).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any, Dict, List, Mapping, Optional, Sequence

from gyro_sim.cli import ArgumentParser, add_scenario_args, run, scenario_values
from gyro_sim.errors import GyroSimError, ModelError
from gyro_sim.model.esg import TORQUE_NAMES, EsgParams
from gyro_sim.model.stepper import esg_params
from gyro_sim.params import resolve
from gyro_sim.theory import ExactCycle, FirstOrderCycle, PolarFocus, exact, first_order, polar, predictions_json

__all__ = ["main", "prediction_dict", "esg_prediction_dict", "format_esg", "DEFAULT_SCENARIO"]

PROG = "gyro_predict"
DEFAULT_SCENARIO = "moscow_stable"
_GYROCOMPASS_MODULE = "gyro_sim.theory.compass_equilibria"


def _focus_exact(params: EsgParams) -> Optional[PolarFocus]:
    try:
        return polar.focus_exact(params)
    except ModelError:
        return None  # torques too large for a focus near the pole


def esg_prediction_dict(params: EsgParams) -> Dict[str, Any]:
    """Seed 000's predictions as ``gyro_predict --json`` prints them, without ``params`` (docs/outputs.md).

    ``polar_focus`` (first order, seed 8.1-8.2) and ``polar_focus_exact``
    (equilibrium of the full model) are ``None`` on other bases.
    """
    is_polar = params.base == "polar"
    return {
        "model": "esg",
        **predictions_json(
            first_order.cycles(params),
            exact.cycles(params),
            polar.focus(params) if is_polar else None,
            _focus_exact(params) if is_polar else None,
        ),
    }


def _gyrocompass():
    """The gyrocompass theory, imported only when asked for (another package layer owns it)."""
    try:
        import importlib

        return importlib.import_module(_GYROCOMPASS_MODULE)
    except ModuleNotFoundError as exc:
        if exc.name != _GYROCOMPASS_MODULE:
            raise
        raise ModelError(f"model gyrocompass: its theory module {_GYROCOMPASS_MODULE} is not installed") from None


def prediction_dict(values: Mapping[str, Any]) -> Dict[str, Any]:
    """The predictions for a full, checked parameter set (:func:`gyro_sim.params.resolve`), either model."""
    if values["model"] == "gyrocompass":
        return dict(_gyrocompass().prediction_dict(values))
    return esg_prediction_dict(esg_params(values))


# -- the table for people -------------------------------------------------------

def _pair(cycle: ExactCycle, first: Sequence[FirstOrderCycle]) -> Optional[FirstOrderCycle]:
    """The first-order cycle an exact one continues: same stability, nearest in rho."""
    same = [c for c in first if c.stable == cycle.stable]
    return min(same, key=lambda c: abs(c.rho_deg - cycle.mean_rho_deg)) if same else None


def _stability(stable: bool) -> str:
    return "stable" if stable else "unstable"


def format_esg(params: EsgParams, earth_rate: float) -> str:
    """Seed 000's predictions as a table for people; ``earth_rate`` (rad/s) converts periods to hours."""
    fo = first_order.cycles(params)
    ex = exact.cycles(params)
    torques = " ".join(f"{n}={getattr(params, n):g}" for n in TORQUE_NAMES)
    base = params.base + (f" (rpy {', '.join(f'{a:g}' for a in params.base_rpy_deg)} deg)"
                          if params.base == "custom" else "")
    lines: List[str] = [
        f"seed 000 gyroscope: {base} base, latitude {params.latitude_deg:g} deg",
        f"  torques: {torques}",
        "",
        "First order (seed eqs. 5.1, 6.2, 7.7): zeros of mu' = f(mu)",
    ]
    if fo:
        lines.append(f"  {'mu':>10} {'rho [deg]':>10} {'df/dmu':>11}")
        for c in fo:
            note = " (tangency: double root)" if c.slope == 0.0 else ""
            lines.append(f"  {c.mu:10.6f} {c.rho_deg:10.4f} {c.slope:11.3e}  {_stability(c.stable)}{note}")
    else:
        lines.append("  no cycle in (-1, 1)")
    lines += ["", "Full model: fixed points of the return map on the section sigma = 0"]
    if ex:
        header = f"  {'section rho':>11} {'mean rho':>9} {'period':>9} {'period':>8} {'P_(mu)':>9}"
        lines.append(header.replace("_", "'"))
        lines.append(f"  {'[deg]':>11} {'[deg]':>9} {'[tau]':>9} {'[h]':>8}")
        for c in ex:
            hours = c.period_tau / earth_rate / 3600.0
            lines.append(f"  {c.section_rho_deg:11.4f} {c.mean_rho_deg:9.4f} {c.period_tau:9.5f} {hours:8.4f} "
                         f"{c.multiplier:9.5f}  {_stability(c.stable)}")
    else:
        lines.append("  no closed orbit found away from the poles")
    lines += ["", "Gap (full model's mean rho - first-order rho)"]
    if ex:
        for c in ex:
            mate = _pair(c, fo)
            if mate is None:
                lines.append(f"  {_stability(c.stable):>8} cycle at {c.mean_rho_deg:.4f} deg: "
                             "no first-order counterpart")
            else:
                lines.append(f"  {_stability(c.stable):>8} cycle: {c.mean_rho_deg:.4f} - {mate.rho_deg:.4f} "
                             f"= {c.mean_rho_deg - mate.rho_deg:+.4f} deg")
    else:
        lines.append("  -")
    if params.base == "polar":
        f1 = polar.focus(params)
        fx = _focus_exact(params)
        lines += ["", "Polar focus (seed section 8; alpha2c with the erratum corrected)",
                  f"  {'':8} {'first order':>14} {'full model':>14}"]
        rows = (("alpha1c", f1.alpha1c, fx and fx.alpha1c, "rad"), ("alpha2c", f1.alpha2c, fx and fx.alpha2c, "rad"),
                ("lambda", f1.lam, fx and fx.lam, "1/tau"), ("nu", f1.nu, fx and fx.nu, "1/tau"))
        for name, a, b, unit in rows:
            full = f"{b:14.6e}" if b is not None else f"{'-':>14}"
            lines.append(f"  {name:8} {a:14.6e} {full}  {unit}")
        lines.append(f"  {'stable focus (lambda > 0)' if f1.stable else 'unstable focus (lambda <= 0)'}; "
                     f"centre {math.degrees(math.hypot(f1.alpha1c, f1.alpha2c)):.4f} deg from the pole")
    return "\n".join(lines)


# -- command line -----------------------------------------------------------------

def _parser() -> ArgumentParser:
    parser = ArgumentParser(
        prog=PROG,
        description="First-order and exact theory for a gyroscope parameter set: seed 000's limit cycles "
                    "(first order and full model) and polar focus, or seed 002's gyrocompass equilibria.",
    )
    add_scenario_args(parser, default=DEFAULT_SCENARIO)
    parser.add_argument("--json", action="store_true", help="print the predictions as JSON (keys: docs/outputs.md)")
    return parser


def _body(args: argparse.Namespace) -> int:
    values = resolve(scenario_values(args))
    if values["model"] == "gyrocompass":
        module = _gyrocompass()
        if args.json:
            pred = dict(module.prediction_dict(values))
        else:
            print(module.format_prediction(values))
            return 0
    else:
        params = esg_params(values)
        if not args.json:
            print(format_esg(params, values["earth_rate"]))
            return 0
        pred = esg_prediction_dict(params)
    pred["params"] = values
    try:
        text = json.dumps(pred, indent=2, allow_nan=False)
    except ValueError as exc:  # a NaN or inf would break every JSON consumer
        raise GyroSimError(f"internal error: non-finite number in the prediction ({exc})") from None
    print(text)
    return 0


def main(argv: Optional[Sequence[str]] = None) -> None:
    """Entry point of ``gyro_predict``."""
    args = _parser().parse_args(sys.argv[1:] if argv is None else list(argv))
    run(PROG, lambda: _body(args))


if __name__ == "__main__":
    main()
