"""What one campaign point computes (pure: no DDS, no Dask).

* :func:`evaluate_theory` -- the theory of a batch of parameter sets, the
  ``predicted`` object ``gyro_predict --json`` prints, one per set, with the
  exact-cycle search of the whole batch vectorised (:func:`gyro_sim.theory.exact.cycles_batch`).
* :func:`run_headless` -- ``gyro_stack`` without DDS: the same stepper
  (:func:`gyro_sim.model.stepper.make_stepper`, seen through the same
  :class:`~gyro_sim.model.sensor.SensedStepper`) on the same sample grid, its
  measured samples handed one by one to the same :class:`~gyro_monitor.session.MonitorSession`,
  and the same stop rule (:func:`gyro_monitor.verdict.settled`), checked on
  each revolution's mean as ``gyro_stack`` does.
* :func:`run_points` -- a batch of points in a mode, each turned into a row
  (status ok or error with its text, wall time); a point that raises does
  not stop the batch.
* :func:`flatten` -- nested results into ``a.b.c`` columns (lists of objects
  become objects of lists), the form of a results table's columns.
"""

from __future__ import annotations

import json
import time
import traceback
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Union

from gyro_monitor.session import MonitorSession, Outputs
from gyro_monitor.verdict import Held, settled
from gyro_sim.errors import GyroSimError
from gyro_sim.model.sensor import SensedStepper
from gyro_sim.model.stepper import make_stepper, sample_period_s, sample_stamp_ns

__all__ = ["evaluate_theory", "run_headless", "run_points", "flatten", "theory_summary", "TheoryResult"]

TheoryResult = Union[Dict[str, Any], BaseException]


def _theory_one(values: Mapping[str, Any], cycles: Optional[Sequence[Any]] = None) -> Dict[str, Any]:
    """The ``predicted`` object for one full parameter set: the monitor's theory facade
    (seed 000; ``cycles``: its exact cycles if already found) or the gyrocompass theory
    (seed 002), what gyro_predict --json prints."""
    if values["model"] == "gyrocompass":
        from gyro_sim.theory import compass_equilibria

        return dict(compass_equilibria.prediction_dict(values))
    from gyro_monitor.predictions import predict

    pred = predict(values, cycles=cycles)
    if pred.errors:
        raise GyroSimError("; ".join(pred.errors))
    return pred.to_json()


def _batch_cycles(batch: Sequence[Mapping[str, Any]]) -> Dict[int, Sequence[Any]]:
    """The exact cycles of the batch's seed-000 points, found together (:func:`gyro_sim.theory.exact.cycles_batch`),
    by position; a point whose search failed is left out (its own search then reports why)."""
    from gyro_sim.model.stepper import esg_params
    from gyro_sim.theory import exact

    where, params = [], []
    for i, values in enumerate(batch):
        if values["model"] == "gyrocompass":
            continue
        try:
            params.append(esg_params(values))
        except Exception:  # noqa: BLE001 - reported by the point's own evaluation
            continue
        where.append(i)
    return {i: res for i, res in zip(where, exact.cycles_batch(params)) if not isinstance(res, BaseException)}


def evaluate_theory(batch: Sequence[Mapping[str, Any]]) -> List[TheoryResult]:
    """The theory of each parameter set in ``batch``: its ``predicted`` dict, or the exception
    it raised.  The full model's cycles of all seed-000 points are searched at once, one
    vectorised integration per stage of the search (exact.cycles_batch: the cycles exact.cycles
    finds for each alone)."""
    found = _batch_cycles(batch)
    out: List[TheoryResult] = []
    for i, values in enumerate(batch):
        try:
            out.append(_theory_one(values, found.get(i)))
        except Exception as exc:  # noqa: BLE001 - a failing point is a result, not the campaign's end
            out.append(exc)
    return out


def theory_summary(pred: Mapping[str, Any]) -> Dict[str, Any]:
    """The numbers a map draws, from one ``predicted`` dict (seed 000):

    ``cycle_exists`` (the full model has a closed orbit), ``stable_cycle`` (one of them
    stable), ``rho_star_deg`` and ``multiplier`` (the stable exact cycle's mean rho and
    P'(mu); the first if several), ``rho_star_first_order_deg`` (the stable first-order
    cycle nearest it) and ``gap_deg`` (exact minus first order).
    """
    exact = (pred.get("exact") or {}).get("cycles") or []
    first = (pred.get("first_order") or {}).get("cycles") or []
    stable = [c for c in exact if c["stable"]]
    out: Dict[str, Any] = {"cycle_exists": bool(exact), "stable_cycle": bool(stable),
                           "first_order_exists": bool(first), "rho_star_deg": None, "multiplier": None,
                           "rho_star_first_order_deg": None, "gap_deg": None}
    if stable:
        c = stable[0]
        out["rho_star_deg"], out["multiplier"] = c["mean_rho_deg"], c["multiplier"]
        mates = [f for f in first if f["stable"]]
        if mates:
            mate = min(mates, key=lambda f: abs(f["rho_deg"] - c["mean_rho_deg"]))
            out["rho_star_first_order_deg"] = mate["rho_deg"]
            out["gap_deg"] = c["mean_rho_deg"] - mate["rho_deg"]
    return out


class _Watch(Outputs):
    """The session's outputs a headless run needs: the stop rule on each revolution's mean
    (where gyro_stack looks, through its /gyro/cone_angle_mean subscription)."""

    def __init__(self, hold_revolutions: int):
        self.session: Optional[MonitorSession] = None
        self.held = Held()
        self.hold = hold_revolutions
        self.stop = False

    def revolution_mean(self, t_ns: int, rad: float) -> None:
        est = self.session.estimator if self.session is not None else None
        if est is not None and not self.stop:
            self.stop = settled(self.held, est.state, est.revolutions, self.hold)


def run_headless(values: Mapping[str, Any], options: Mapping[str, Any], max_revolutions: int) -> Dict[str, Any]:
    """One simulated run judged by the monitor, as ``gyro_stack --no-bag`` runs it, without DDS.

    Returns the session's summary (verdict, converged, revolutions, rho_mean_deg,
    predicted, data_only, identified, values, ... -- whatever it carries) plus
    ``samples_published``, ``samples_monitored``, ``simulator_error`` and
    ``revolutions_to_converge`` (the revolutions when CONVERGED, else None).
    """
    sim_values = dict(values, revolutions=max_revolutions)
    # what gyro_sim's node publishes on /gyro/gimbal: the model seen through the sensor
    stepper = SensedStepper(make_stepper(sim_values), sim_values)
    dt_s = sample_period_s(sim_values)
    limit = int(max_revolutions) * int(sim_values["samples_per_revolution"])
    watch = _Watch(0)
    session = MonitorSession(options, outputs=watch, strict=True)
    watch.session = session
    watch.hold = int(session.options["hold_revolutions"])
    session.configure(dict(sim_values), "from the campaign")
    names = list(stepper.joint_names)
    published = 0
    error: Optional[str] = None
    while published < limit and not watch.stop:
        try:
            stepper.advance(dt_s)
        except GyroSimError as exc:  # the model cannot go on: gyro_sim's node stops the same way
            error = f"stopped at sample {published}: {exc}"
            break
        published += 1
        measured = stepper.measurement()
        if measured is not None:  # a sample the sensor dropped never reaches the monitor
            session.on_sample(sample_stamp_ns(published, dt_s), names, list(measured))
    out = session.summary()
    out["samples_published"] = published
    out["samples_monitored"] = session.samples_received
    out["simulator_error"] = error
    out["revolutions_to_converge"] = out.get("revolutions") if out.get("converged") else None
    return out


def _error_text(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return f"{type(exc).__name__}: {text}"


def run_points(points: Sequence[Mapping[str, Any]], mode: str, options: Mapping[str, Any],
               worker: str = "local", clock: Callable[[], float] = time.perf_counter) -> List[Dict[str, Any]]:
    """Rows for ``points`` (each ``{"id", "index", "axes", "values", "revolutions"}``) in ``mode``.

    A row: ``id, index, status ("ok" | "error"), error, wall_s, worker, axes, params``
    and, by mode, ``theory`` (the predicted dict) and ``summary`` (its map numbers),
    ``sim`` (:func:`run_headless`).  A point's exception becomes its ``error`` text
    (type and message); the traceback's last line is kept in ``error_where``.
    """
    rows: List[Dict[str, Any]] = []
    theory: List[TheoryResult] = []
    t_theory = 0.0
    if mode in ("theory", "both"):
        t0 = clock()
        theory = evaluate_theory([p["values"] for p in points])
        t_theory = (clock() - t0) / max(1, len(points))
    for i, p in enumerate(points):
        row: Dict[str, Any] = {"id": p["id"], "index": p["index"], "status": "ok", "error": None,
                               "error_where": None, "wall_s": t_theory, "worker": worker,
                               "axes": dict(p["axes"]), "params": dict(p["values"])}
        errors: List[BaseException] = []
        if theory:
            res = theory[i]
            if isinstance(res, BaseException):
                errors.append(res)
            else:
                row["theory"] = res
                if p["values"]["model"] == "esg":
                    row["summary"] = theory_summary(res)
        if mode in ("sim", "both"):
            t0 = clock()
            try:
                row["sim"] = run_headless(p["values"], options, p["revolutions"])
                if row["sim"]["simulator_error"]:
                    errors.append(GyroSimError(row["sim"]["simulator_error"]))
            except Exception as exc:  # noqa: BLE001
                errors.append(exc)
            row["wall_s"] += clock() - t0
        if errors:
            row["status"] = "error"
            row["error"] = "; ".join(_error_text(e) for e in errors)
            tb = traceback.extract_tb(errors[0].__traceback__)
            row["error_where"] = f"{tb[-1].filename}:{tb[-1].lineno}" if tb else None
        rows.append(row)
    return rows


def flatten(obj: Any, prefix: str = "") -> Dict[str, Any]:
    """``{"a": {"b": 1}, "c": [{"d": 2}]}`` -> ``{"a.b": 1, "c": '[{"d": 2}]'}``.

    Mappings become dotted columns; a list of objects (cycles, equilibria) and an
    empty list become one JSON text column, so that a point with no cycle and a
    point with three share the column; non-empty lists of scalars stay lists.  An empty or None mapping is one
    None column.
    """
    out: Dict[str, Any] = {}
    if isinstance(obj, Mapping):
        if not obj and prefix:
            out[prefix] = None
        for k, v in obj.items():
            out.update(flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    if isinstance(obj, (list, tuple)) and (not obj or any(isinstance(x, (Mapping, list, tuple)) for x in obj)):
        out[prefix] = json.dumps(obj, sort_keys=True)
        return out
    out[prefix] = list(obj) if isinstance(obj, tuple) else obj
    return out
