"""A rig's data through the monitor: an instrument file and a :class:`~gyro_sim.rigdata.RigSeries`.

The instrument file configures the estimator (no ``/gyro/config``): its
named torques are nominal, the others unknown, started at 0 by the fit.  The
samples go in with their own stamps, relative to the first (the equations in
gimbal angles are autonomous: the origin does not matter), into the same
:class:`~gyro_monitor.session.MonitorSession` as a live run.  The estimator's
nominal sample period is the data's median interval (a nominal figure for its
hole and reset thresholds; the cutter, the fits and the verdict take each
sample at its own time).  The summary adds what the rig data need:

* ``torques_nominal`` and ``torques_unknown``, from the instrument file;
* ``torques``: each torque's fitted value, its sd (null where not fitted),
  ``identifiable`` (false: this base and these data cannot tell it apart, and
  the cycle is given on its starting value, 0 for an unknown torque), and
  ``held_at`` (that value, or null);
* ``sampling``: the median interval, and the gaps (a stretch longer than
  :data:`GAP_INTERVALS` median intervals): counted, their longest, a warning.
"""

from __future__ import annotations

import math
from typing import Any, Dict, List, Mapping, Optional

import numpy as np

from gyro_monitor.session import MonitorSession
from gyro_sim.errors import RigDataError
from gyro_sim.model.esg import TORQUE_NAMES
from gyro_sim.rigdata import Instrument, RigSeries
from gyro_sim.rigdata.foreign_bag import DEFAULT_JOINTS

__all__ = ["GAP_INTERVALS", "analyse_series", "rig_values", "sampling_summary", "torque_keys", "torque_table"]

#: an interval longer than this many median sample intervals is a gap (counted and reported, a warning)
GAP_INTERVALS = 5.0
#: the fewest samples a series may have (a fit needs more; the monitor says so)
_MIN_SAMPLES = 2


def sampling_summary(series: RigSeries) -> Dict[str, Any]:
    """Median interval (s), gaps longer than :data:`GAP_INTERVALS` of it (count, longest, total s)."""
    dt = np.diff(series.stamps_ns).astype(np.float64) * 1e-9
    median = float(np.median(dt)) if len(dt) else math.nan
    long = dt[dt > GAP_INTERVALS * median] if len(dt) else dt
    return {"samples": len(series), "samples_skipped": series.samples_skipped,
            "span_s": float(dt.sum()), "median_interval_s": median,
            "min_interval_s": float(dt.min()) if len(dt) else math.nan,
            "max_interval_s": float(dt.max()) if len(dt) else math.nan,
            "gaps": int(len(long)), "longest_gap_s": float(long.max()) if len(long) else 0.0,
            "gap_time_s": float(long.sum())}


def torque_table(instrument: Instrument, fitted: Optional[Mapping[str, Any]]) -> Dict[str, Dict[str, Any]]:
    """Each torque: ``source`` (nominal or unknown), ``start`` (where the fit started it),
    ``value``, ``sd``, ``identifiable`` and ``held_at`` from the fit (``fitted_cycle`` JSON;
    value, sd and identifiable null without a fit)."""
    ok = fitted is not None and fitted.get("status") in ("ok", "no_cycle")
    held = set(fitted.get("fixed_torques", ())) if ok else set()
    out: Dict[str, Dict[str, Any]] = {}
    for name in TORQUE_NAMES:
        start = instrument.torques_nominal.get(name, 0.0)
        row: Dict[str, Any] = {"source": "nominal" if name in instrument.torques_nominal else "unknown",
                               "start": start, "value": None, "sd": None, "identifiable": None, "held_at": None}
        if ok:
            identifiable = name not in held
            row.update(value=fitted["torques"].get(name), identifiable=identifiable,
                       sd=fitted["torques_sd"].get(name) if identifiable else None,
                       held_at=None if identifiable else start)
        out[name] = row
    return out


def torque_keys(instrument: Instrument, fitted: Optional[Mapping[str, Any]]) -> Dict[str, Any]:
    """``torques_nominal``, ``torques_unknown`` and ``torques`` (:func:`torque_table`) of a summary."""
    return {"torques_nominal": dict(instrument.torques_nominal), "torques_unknown": list(instrument.torques_unknown),
            "torques": torque_table(instrument, fitted)}


def _held_note(table: Mapping[str, Mapping[str, Any]]) -> str:
    held = [n for n, r in table.items() if r["identifiable"] is False]
    if not held:
        return ""
    parts = [f"{n} = {table[n]['held_at']:g} ({table[n]['source']})" for n in held]
    return ("; not identifiable from these data on this base, the cycle is given on "
            + ", ".join(parts))


def rig_values(series: RigSeries, instrument: Instrument) -> Dict[str, Any]:
    """The estimator's parameter set for this series: the instrument's, with the nominal sample
    period the data's median interval (:meth:`~gyro_sim.rigdata.Instrument.monitor_values`).
    What ``gyro_import`` writes as ``/gyro/config``."""
    return instrument.monitor_values(sampling_summary(series)["median_interval_s"])


def analyse_series(series: RigSeries, instrument: Instrument, options: Optional[Mapping[str, Any]] = None
                   ) -> Dict[str, Any]:
    """The monitor session's summary over a rig's series (keys: docs/outputs.md, "Rig data")."""
    if len(series) < _MIN_SAMPLES:
        raise RigDataError(f"{series.source}: {len(series)} sample(s) with both angles; the monitor needs "
                           f"at least {_MIN_SAMPLES}")
    sampling = sampling_summary(series)
    session = MonitorSession(options or {}, strict=True)
    session.configure(rig_values(series, instrument), f"from {instrument.source}")
    rel = series.stamps_ns - series.stamps_ns[0]
    for t_ns, a1, a2 in zip(rel.tolist(), series.alpha1.tolist(), series.alpha2.tolist()):
        session.on_sample(t_ns, DEFAULT_JOINTS, (a1, a2))
    session.finish()
    session.close()
    out = session.summary()
    keys = torque_keys(instrument, out.get("fitted_cycle"))
    note = _held_note(keys["torques"])
    warnings: List[str] = []
    if sampling["gaps"]:
        warnings.append(f"{sampling['gaps']} gap(s) longer than {GAP_INTERVALS:g} median sample intervals "
                        f"({sampling['median_interval_s']:.4g} s), the longest {sampling['longest_gap_s']:.4g} s")
    out["message"] = out["message"] + note + "".join(f"; {w}" for w in warnings)
    if note and out.get("fitted_cycle") is not None:
        out["fitted_cycle"]["message"] += note
    out.update(source=series.source, instrument=instrument.source,
               first_stamp_ns=int(series.stamps_ns[0]), sampling=sampling, warnings=warnings, **keys)
    out["values"]["sampling_gaps"] = sampling["gaps"]
    return out
