"""A campaign file: its schema, its checks and the points it stands for (pure).

A campaign is a YAML mapping (``docs/campaigns.md`` is the user's page)::

    base: {scenario: moscow_stable}   # or {params: FILE}, relative to the campaign file
    set: {samples_per_revolution: 60} # fixed simulator parameters over the base (optional)
    monitor: {hold_revolutions: 3}    # monitor parameters over the base's gyro_monitor section
    mode: theory                      # theory | sim | both
    revolutions: 100                  # sim: most revolutions per point (as gyro_stack --revolutions)
    axes:                             # simulator parameters; grids make a cartesian product
      m21: {linspace: [-0.2, 0.2, 21]}
      m22: {list: [0.05, 0.1]}
      mc1: {uniform: [-0.01, 0.01]}   # random draws: low, high ...
      mc2: {normal: [0.0, 0.003]}     # ... or mean, standard deviation
    monte_carlo: {count: 100, seed: 1}  # draws of the random axes per grid point
    batch: 4                          # points per task (optional)

Every point is the base, then ``set``, then its axis values, resolved with
:func:`gyro_sim.params.resolve`.  The campaign's size is known from the file
(:func:`gyro_sim.campaign.points.size`) and checked against a limit before any
value is made; below it, every axis value and every draw is checked against
its parameter's range (a point's validity is its values' validity, one by one),
so a value out of range anywhere refuses the whole campaign
(:class:`~gyro_sim.errors.ParamsError`, one line naming the first point it
spoils) before any work starts, and the points themselves are made one at a
time as the run needs them (:meth:`Campaign.iter_points`).  A point's identity
is a hash of what decides its result: its resolved parameters, the monitor's
resolved options, the mode and the revolution limit.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, Dict, Iterator, List, Mapping, Optional, Tuple

import numpy as np
import yaml

from gyro_monitor.params import MONITOR_NODE, MONITOR_PARAMS, resolve_options
from gyro_sim.errors import ParamsError
from gyro_sim.params import SIM_NODE, SIM_PARAMS, load_params_file, resolve
from gyro_sim.resources import scenario_file

from .points import GRID_KINDS, RANDOM_KINDS, Axis, Draws, grid_combos, size, strides

__all__ = ["Campaign", "Point", "Axis", "load_campaign", "parse_campaign", "point_id", "MODES", "GRID_KINDS",
           "RANDOM_KINDS", "DEFAULT_MAX_REVOLUTIONS"]

MODES = ("theory", "sim", "both")
TOP_KEYS = ("base", "set", "monitor", "mode", "revolutions", "axes", "monte_carlo", "batch")
#: as gyro_stack: without a revolution limit anywhere, a run stops after this many
DEFAULT_MAX_REVOLUTIONS = 200
_SPECS = {s.name: s for s in SIM_PARAMS}


@dataclass(frozen=True)
class Point:
    """One parameter set of a campaign: its id, its axis values and the full resolved set."""

    id: str
    index: int
    axes: Dict[str, Any]
    values: Dict[str, Any]
    revolutions: int


@dataclass
class Campaign:
    source: str
    mode: str
    base: Dict[str, Any]
    fixed: Dict[str, Any]
    monitor: Dict[str, Any]
    revolutions: Optional[int]
    axes: Tuple[Axis, ...]
    count: int
    seed: Optional[int]
    batch: Optional[int]
    #: the base's simulator values, under ``set`` and the axes in every point
    base_values: Dict[str, Any] = field(default_factory=dict)
    draws: Optional[Draws] = field(default=None, repr=False)

    @property
    def grid_axes(self) -> Tuple[Axis, ...]:
        return tuple(a for a in self.axes if not a.random)

    @property
    def random_axes(self) -> Tuple[Axis, ...]:
        return tuple(a for a in self.axes if a.random)

    @property
    def size(self) -> int:
        """How many points the campaign has (from its axes; nothing is made)."""
        return size(self.grid_axes, self.count)

    def iter_points(self) -> Iterator[Point]:
        """The points in order, made one at a time."""
        count = self.count or 1
        streams = [self.draws.stream(k) for k in range(len(self.random_axes))] if self.draws else []
        names = [a.name for a in self.grid_axes]
        index = 0
        for combo in grid_combos(self.grid_axes):
            for _ in range(count):
                axes = dict(zip(names, combo))
                for a, stream in zip(self.random_axes, streams):
                    axes[a.name] = next(stream)
                yield self._make(index, axes)
                index += 1

    def point(self, index: int) -> Point:
        """The point at ``index``, made alone."""
        grid = self.grid_axes
        axes = {a.name: a.value(index // stride % a.length) for a, stride in zip(grid, strides(grid, self.count))}
        for k, a in enumerate(self.random_axes):
            axes[a.name] = next(self.draws.stream(k, index))
        return self._make(index, axes)

    def _make(self, index: int, axes: Dict[str, Any]) -> Point:
        overrides = dict(self.base_values)
        overrides.update(self.fixed)
        overrides.update(axes)
        try:
            values = resolve(overrides)
        except ParamsError as exc:
            where = ", ".join(f"{k}={v!r}" for k, v in axes.items())
            raise _fail(self.source, f"point {index} ({where}): {exc}") from None
        revs = int(self.revolutions or values["revolutions"] or DEFAULT_MAX_REVOLUTIONS)
        return Point(point_id(values, self.monitor, self.mode, revs), index, axes, values, revs)

    def metadata(self) -> Dict[str, Any]:
        """What a results table carries about its campaign (``gyro_plot sweep`` reads it)."""
        return {"mode": self.mode, "axes": [a.to_json() for a in self.axes], "count": self.count,
                "seed": self.seed, "points": self.size, "monitor": self.monitor}


def _fail(source: str, text: str) -> ParamsError:
    return ParamsError(f"{source}: {text}")


def _number(source: str, where: str, x: Any) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise _fail(source, f"{where} must be a finite number, got {x!r}")
    return float(x)


def _pair(source: str, where: str, x: Any) -> Tuple[float, float]:
    if not isinstance(x, (list, tuple)) or len(x) != 2:
        raise _fail(source, f"{where} must be a list of 2 numbers, got {x!r}")
    return _number(source, where, x[0]), _number(source, where, x[1])


def _as_param(name: str, value: Any) -> Any:
    """An axis value in the parameter's type: integral floats for integer parameters
    (``linspace: [60, 120, 3]``) become ints; anything else is left for resolve to judge."""
    spec = _SPECS[name]
    if spec.kind == "integer" and isinstance(value, float) and value.is_integer():
        return int(value)
    return value


def _axis(source: str, name: Any, body: Any) -> Axis:
    if not isinstance(name, str) or name not in _SPECS:
        raise _fail(source, f"axes: {name!r} is not a simulator parameter (see gyro_sim's parameter table)")
    if not isinstance(body, dict) or len(body) != 1:
        raise _fail(source, f"axes.{name} must be one of {{linspace: [start, stop, n]}}, {{list: [...]}}, "
                            f"{{uniform: [low, high]}}, {{normal: [mean, std]}}; got {body!r}")
    (kind, arg), = body.items()
    where = f"axes.{name}.{kind}"
    if kind == "linspace":
        if not isinstance(arg, (list, tuple)) or len(arg) != 3:
            raise _fail(source, f"{where} must be [start, stop, n], got {arg!r}")
        start, stop = _number(source, where, arg[0]), _number(source, where, arg[1])
        n = arg[2]
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise _fail(source, f"{where}: n must be a positive integer, got {n!r}")
        return Axis(name, kind, (), (start, stop), n, partial(_as_param, name))
    elif kind == "list":
        if not isinstance(arg, (list, tuple)) or not arg:
            raise _fail(source, f"{where} must be a non-empty list, got {arg!r}")
        values = tuple(_as_param(name, v) for v in arg)
    elif kind in RANDOM_KINDS:
        if _SPECS[name].kind != "double":
            raise _fail(source, f"{where}: random draws need a double parameter, {name} is {_SPECS[name].kind}")
        a, b = _pair(source, where, arg)
        if kind == "uniform" and not a < b:
            raise _fail(source, f"{where}: low must be below high, got {arg!r}")
        if kind == "normal" and not b > 0.0:
            raise _fail(source, f"{where}: the standard deviation must be > 0, got {b!r}")
        return Axis(name, kind, (), (a, b))
    else:
        raise _fail(source, f"axes.{name}: unknown kind {kind!r}; expected one of "
                            f"{', '.join(GRID_KINDS + RANDOM_KINDS)}")
    seen = set()
    for v in values:
        key = json.dumps(v)
        if key in seen:
            raise _fail(source, f"{where} gives {v!r} twice: a point would be run twice")
        seen.add(key)
    return Axis(name, kind, values)


def _check_values(camp: Campaign) -> None:
    """Refuse the campaign at its first point with a value out of range or the same parameters as
    an earlier one, looking at each axis value and draw once (a point is valid if its base, ``set``
    and each of its values are: :func:`gyro_sim.params.resolve` checks them one by one)."""
    grid = camp.grid_axes
    first_bad: List[int] = []
    for a, stride in zip(grid, strides(grid, camp.count)):
        spec = _SPECS[a.name]
        seen: Dict[str, int] = {}
        previous = None
        for i, v in enumerate(a.grid_values()):
            if spec.check(v) is not None:
                first_bad.append(i * stride)
                break
            key = json.dumps(spec.coerce(v))
            if a.kind == "linspace" and key == previous:  # linspace values are monotonic: repeats are neighbours
                raise _fail(camp.source, f"axes.{a.name}.linspace gives {v!r} twice: a point would be run twice")
            earlier = seen.get(key) if a.kind == "list" else None
            if earlier is not None:
                raise _fail(camp.source, f"points {earlier * stride} and {i * stride} have the same parameters")
            if a.kind == "list":
                seen[key] = i
            previous = key

    random = camp.random_axes

    def check(k: int, start: int, chunk: np.ndarray) -> None:
        spec = _SPECS[random[k].name]
        bad = np.zeros(chunk.shape, bool)
        if spec.min is not None:
            bad |= chunk < spec.min
        if spec.max is not None:
            bad |= chunk > spec.max
        if bad.any():
            first_bad.append(start + int(np.argmax(bad)))

    if random:
        camp.draws = Draws(random, camp.seed, camp.size, check)
    if _spoilt(camp, 0):  # the base or set is out of range: every point is
        first_bad.append(0)
    if first_bad:
        camp.point(min(first_bad))  # raises, naming the point and its first bad value
        raise AssertionError("a value was found out of range that resolve accepts")  # pragma: no cover


def _spoilt(camp: Campaign, index: int) -> bool:
    try:
        camp.point(index)
    except ParamsError:
        return True
    return False


def _mapping(source: str, doc: Mapping[str, Any], key: str) -> Dict[str, Any]:
    value = doc.get(key)
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise _fail(source, f"{key} must be a mapping, got {type(value).__name__} {value!r}")
    return dict(value)


def _base(source: str, doc: Mapping[str, Any], here: Path) -> Tuple[Dict[str, Any], Dict[str, Any], Dict[str, Any]]:
    """The base's simulator values, its monitor section, and how it was named."""
    base = doc.get("base")
    if base is None:
        return {}, {}, {}
    if not isinstance(base, dict) or len(base) != 1 or next(iter(base)) not in ("scenario", "params"):
        raise _fail(source, f"base must be {{scenario: NAME}} or {{params: FILE}}, got {base!r}")
    (kind, name), = base.items()
    if not isinstance(name, str) or not name:
        raise _fail(source, f"base.{kind} must be a name, got {name!r}")
    path = scenario_file(name) if kind == "scenario" else (here / name)
    return load_params_file(path, SIM_NODE), load_params_file(path, MONITOR_NODE, MONITOR_PARAMS), {kind: name}


def point_id(values: Mapping[str, Any], options: Mapping[str, Any], mode: str, revolutions: int) -> str:
    """A point's identity: what decides its result, hashed (canonical JSON, sha256)."""
    text = json.dumps({"values": values, "monitor": options, "mode": mode, "revolutions": revolutions},
                      sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def parse_campaign(text: str, source: str = "campaign", here: Path = Path("."),
                   max_points: Optional[int] = None) -> Campaign:
    """Check a campaign document (ParamsError: one line naming the problem); its points are made
    by :meth:`Campaign.iter_points`.  ``max_points``: refuse a campaign of more points, counted
    from the axes before any value is made."""
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
        raise _fail(source, f"not valid YAML{where}: {getattr(exc, 'problem', None) or exc}") from None
    if not isinstance(doc, dict):
        raise _fail(source, f"a campaign must be a mapping, got {type(doc).__name__}")
    unknown = [k for k in doc if k not in TOP_KEYS]
    if unknown:
        raise _fail(source, f"unknown key {unknown[0]!r}; a campaign has {', '.join(TOP_KEYS)}")
    mode = doc.get("mode")
    if mode not in MODES:
        raise _fail(source, f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    base_values, base_monitor, base = _base(source, doc, here)
    fixed = _mapping(source, doc, "set")
    for name in fixed:
        if name not in _SPECS:
            raise _fail(source, f"set: {name!r} is not a simulator parameter")
    monitor = dict(base_monitor)
    monitor.update(_mapping(source, doc, "monitor"))
    try:
        options = resolve_options(monitor)
    except ParamsError as exc:
        raise _fail(source, f"monitor: {exc}") from None
    unknown_opts = [k for k in monitor if k not in {s.name for s in MONITOR_PARAMS}]
    if unknown_opts:
        raise _fail(source, f"monitor: {unknown_opts[0]!r} is not a monitor parameter")
    revolutions = doc.get("revolutions")
    if revolutions is not None and (isinstance(revolutions, bool) or not isinstance(revolutions, int)
                                    or revolutions <= 0):
        raise _fail(source, f"revolutions must be a positive integer, got {revolutions!r}")
    batch = doc.get("batch")
    if batch is not None and (isinstance(batch, bool) or not isinstance(batch, int) or batch <= 0):
        raise _fail(source, f"batch must be a positive integer, got {batch!r}")
    raw_axes = doc.get("axes")
    if not isinstance(raw_axes, dict) or not raw_axes:
        raise _fail(source, "axes must be a non-empty mapping of simulator parameters to grids or draws")
    axes = tuple(_axis(source, name, body) for name, body in raw_axes.items())
    for a in axes:
        if a.name in fixed:
            raise _fail(source, f"{a.name} is both in set and in axes")
    mc = _mapping(source, doc, "monte_carlo")
    unknown_mc = [k for k in mc if k not in ("count", "seed")]
    if unknown_mc:
        raise _fail(source, f"monte_carlo: unknown key {unknown_mc[0]!r} (count, seed)")
    random_axes = [a for a in axes if a.random]
    count = mc.get("count", 0 if not random_axes else None)
    seed = mc.get("seed")
    if random_axes:
        if isinstance(count, bool) or not isinstance(count, int) or count <= 0:
            raise _fail(source, f"random axes ({random_axes[0].name}) need monte_carlo.count, a positive integer; "
                                f"got {count!r}")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise _fail(source, f"random axes need monte_carlo.seed, a non-negative integer, got {seed!r}")
    elif mc:
        raise _fail(source, "monte_carlo needs at least one random axis (uniform or normal)")
    camp = Campaign(source=source, mode=mode, base=base, fixed=fixed, monitor=options,
                    revolutions=revolutions, axes=axes, count=int(count or 0), seed=seed, batch=batch,
                    base_values=dict(base_values))
    if max_points is not None and camp.size > max_points:
        raise _fail(source, f"{camp.size:,} points, more than the limit of {max_points:,} "
                            f"(gyro_sweep --max-points N raises it)")
    _check_values(camp)
    return camp


def load_campaign(path: "str | Path", max_points: Optional[int] = None) -> Campaign:
    """Read and check a campaign file (ParamsError: one line naming the file and the problem);
    ``max_points`` as :func:`parse_campaign`'s."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ParamsError(f"{path}: no such campaign file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ParamsError(f"{path}: cannot read: {exc}") from None
    return parse_campaign(text, str(path), path.resolve().parent, max_points)
