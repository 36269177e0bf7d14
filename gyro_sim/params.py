"""The simulator's parameters: one table serves the node, the CLIs and the docs.

Pure Python (no rclpy): the node turns each :class:`ParamSpec` into a
declared ROS parameter with a descriptor; ``gyro_predict`` and
``gyro_stack`` read the same ROS params files through
:func:`load_params_file`; the README's table is generated from
:data:`SIM_PARAMS` and tested against what the live node declares.
"""

from __future__ import annotations

import array
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple

import yaml

from .errors import ParamsError, read_text
from .model.esg import TORQUE_NAMES
from .model.integrator import DEFAULT_MAX_STEP
from .topics import MAX_ACK_WINDOW

__all__ = [
    "ParamSpec",
    "RUNTIME_PARAMS",
    "SIM_PARAMS",
    "SIM_NODE",
    "USE_SIM_TIME",
    "check_document",
    "check_value",
    "check_values",
    "config_yaml",
    "load_params_file",
    "load_yaml",
    "node_section",
    "resolve",
    "spec_table",
]

SIM_NODE = "gyro_sim"


class _Loader(yaml.SafeLoader):
    """YAML as rcl reads params files: ``1e-3`` is a number (YAML 1.1 wants ``1.0e-3``)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                   |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                   |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                   |[-+]?\.(?:inf|Inf|INF)
                   |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))


def load_yaml(text: str) -> Any:
    """Parse YAML the way ROS params files are read (numbers like ``1e-3`` included)."""
    return yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: its type, default, bounds and meaning."""

    name: str
    default: Any
    description: str
    min: Optional[float] = None
    max: Optional[float] = None
    choices: Tuple[str, ...] = ()
    read_only: bool = False
    #: which models read it ("esg", "gyrocompass"); empty means all
    models: Tuple[str, ...] = ()
    #: array length for number-array parameters (a list default with length 0 is a string array)
    length: int = 0

    @property
    def kind(self) -> str:
        if self.length:
            return "double[]"
        if isinstance(self.default, (list, tuple)):
            return "string[]"
        if isinstance(self.default, bool):
            return "bool"
        if isinstance(self.default, int):
            return "integer"
        if isinstance(self.default, float):
            return "double"
        return "string"

    def check(self, value: Any) -> Optional[str]:
        """``None`` if ``value`` is acceptable, else the reason, naming the value."""
        kind = self.kind
        if kind == "double[]":
            # array.array: how rclpy hands over a double array set through the parameter service
            if not isinstance(value, (list, tuple, array.array)) or len(value) != self.length:
                return f"{self.name} must be a list of {self.length} numbers, got {value!r}"
            for v in value:
                reason = _check_number(self, v, float)
                if reason:
                    return reason
            return None
        if kind == "string[]":
            return _check_names(self, value)
        if kind == "string":
            if not isinstance(value, str):
                return f"{self.name} must be a string, got {type(value).__name__} {value!r}"
            if self.choices and value not in self.choices:
                return f"{self.name} must be one of {', '.join(self.choices)}, got {value!r}"
            return None
        if kind == "bool":
            if not isinstance(value, bool):
                return f"{self.name} must be true or false, got {value!r}"
            return None
        return _check_number(self, value, int if kind == "integer" else float)

    def coerce(self, value: Any) -> Any:
        """The stored form of an accepted value (ints given for doubles become floats)."""
        if self.kind == "double":
            return float(value)
        if self.kind == "double[]":
            return [float(v) for v in value]
        if self.kind == "string[]":
            return list(value)
        return value

    def range_text(self) -> str:
        if self.choices:
            return " | ".join(self.choices)
        if self.min is None and self.max is None:
            return ""
        lo = "-inf" if self.min is None else _fmt(self.min)
        hi = "inf" if self.max is None else _fmt(self.max)
        return f"[{lo}, {hi}]"


def _fmt(x: float) -> str:
    return f"{x:g}"


def _check_names(spec: ParamSpec, value: Any) -> Optional[str]:
    """A string array: every item a string, one of ``choices`` where there are choices, none twice."""
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
        return f"{spec.name} must be a list of names, got {value!r}"
    for v in value:
        if spec.choices and v not in spec.choices:
            return f"{spec.name}: {v!r} is not one of {', '.join(spec.choices)}"
    twice = sorted({v for v in value if list(value).count(v) > 1})
    if twice:
        return f"{spec.name} names {', '.join(twice)} more than once"
    return None


def _check_number(spec: ParamSpec, value: Any, kind: type) -> Optional[str]:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        want = "an integer" if kind is int else "a number"
        return f"{spec.name} must be {want}, got {type(value).__name__} {value!r}"
    if kind is int and not isinstance(value, int):
        return f"{spec.name} must be an integer, got {value!r}"
    if not math.isfinite(value):
        return f"{spec.name} must be finite, got {value!r}"
    if spec.min is not None and value < spec.min:
        return f"{spec.name} must be >= {_fmt(spec.min)}, got {value!r}"
    if spec.max is not None and value > spec.max:
        return f"{spec.name} must be <= {_fmt(spec.max)}, got {value!r}"
    return None


# Torques are dimensionless, O(0.01..0.1) in real instruments (seed 000, section 3);
# the precessional model needs them well below 1, and the integrator's default
# step keeps its accuracy up to 1 (test_model.py): beyond that is refused.
_T = 1.0

SIM_PARAMS: Tuple[ParamSpec, ...] = (
    ParamSpec("model", "esg", "which gyroscope: esg (seed 000) or gyrocompass (seed 002)",
              choices=("esg", "gyrocompass"), read_only=True),
    ParamSpec("latitude_deg", 55.8, "latitude of the test site, degrees", -90.0, 90.0, read_only=True),
    ParamSpec("base", "polar", "gimbal base orientation: polar (scheme 1), equatorial (scheme 2), "
              "custom (base_rpy_deg)", choices=("polar", "equatorial", "custom"), read_only=True, models=("esg",)),
    ParamSpec("base_rpy_deg", [0.0, 0.0, 0.0], "custom base: roll, pitch, yaw of the base frame "
              "relative to the Earth frame xi, degrees", -360.0, 360.0, read_only=True, models=("esg",), length=3),
    ParamSpec("m11", 0.0, "conservative drift torque, sin(gamma) term (seed eq. 4.2), dimensionless",
              -_T, _T, models=("esg",)),
    ParamSpec("m12", 0.0, "conservative drift torque, sin(2 gamma) term (seed eq. 4.2), dimensionless",
              -_T, _T, models=("esg",)),
    ParamSpec("m21", 0.1, "non-conservative drift torque, sin(gamma) term (seed eq. 4.2), dimensionless",
              -_T, _T, models=("esg",)),
    ParamSpec("m22", 0.1, "non-conservative drift torque, sin(2 gamma) term (seed eq. 4.2), dimensionless",
              -_T, _T, models=("esg",)),
    ParamSpec("mc1", 0.0, "body torque about platform axis x1 (seed eq. 7.2), dimensionless", -_T, _T, models=("esg",)),
    ParamSpec("mc2", 0.0, "body torque about platform axis x2 (seed eq. 7.2), dimensionless", -_T, _T, models=("esg",)),
    ParamSpec("unknown_torques", [], "rig data: torques the instrument does not know; their values in the same "
              "file are not nominal values (an instrument read from it lists them as unknown, at 0); each of "
              "m11 m12 m21 m22 mc1 mc2 at most once; the simulator itself ignores it",
              choices=TORQUE_NAMES, read_only=True, models=("esg",)),
    ParamSpec("rho0_deg", 60.0, "initial cone angle of the spin axis around Earth's axis, degrees",
              0.0, 180.0, read_only=True, models=("esg",)),
    ParamSpec("sigma0_deg", 0.0, "initial phase sigma of the spin axis, degrees", -360.0, 360.0,
              read_only=True, models=("esg",)),
    ParamSpec("earth_rate", 7.292115e-5, "Earth's angular rate U, rad/s (sets seconds = tau / U)",
              1e-9, 1.0, read_only=True),
    ParamSpec("samples_per_revolution", 360, "samples published per 2 pi of tau (one sidereal day)",
              4, 100000, read_only=True),
    ParamSpec("real_time_factor", 0.0, "sim seconds per wall second (the samples due go out "
              "together every 10 ms, or as often as a high rate needs); 0 = as fast as the "
              "acknowledging subscribers keep up, losslessly", 0.0, 1e9),
    ParamSpec("revolutions", 0, "stop after this many revolutions (2 pi of tau); 0 = run until stopped",
              0, 10_000_000, read_only=True),
    ParamSpec("max_step", DEFAULT_MAX_STEP, "largest integration step in tau (the steps are "
              "error-controlled DOP853 steps, the samples its 7th-order dense output); the default keeps "
              "the error in mu below 1e-8 over 100 revolutions",
              1e-6, 1.0, read_only=True),
    ParamSpec("ack_window", 200, "flow control: samples the simulator may run ahead of the slowest "
              "subscriber that acknowledges on gyro/ack (below the topics' queue depth, so none is lost)",
              1, MAX_ACK_WINDOW, read_only=True),
    ParamSpec("wait_for_ackers", 0, "do not start before this many acknowledging subscribers "
              "(monitor, recorder) are on the graph", 0, 100, read_only=True),
    ParamSpec("ack_timeout_s", 30.0, "flow control: an acknowledging subscriber that holds the simulator "
              "back this long (wall s) without a new acknowledgement is dropped: the run goes on without it, "
              "it is reported at the end, and its next acknowledgement takes it back; 0 = wait for it "
              "as long as it is on the graph (a monitor building its predictions on a loaded machine "
              "acknowledges nothing for 10 s and more)", 0.0, 1e6, read_only=True),
    ParamSpec("discovery_wait_s", 4.0, "before the first sample, wait this long (wall s from the node's start) "
              "for discovery to find the subscribers already up, so that a monitor or recorder started first "
              "sees the whole run; ends early once wait_for_ackers > 0 are found.  Above Fast DDS's ~3 s "
              "re-announcement of a participant missed in the first burst (beside a CPU hog, a monitor started "
              "1.5 s before the simulator was found in 5 of 8 starts with 2 s, 8 of 8 with 4 s)",
              0.0, 60.0, read_only=True),
    # -- the sensor (gyro_sim/model/sensor.py); every term 0: the bare model's numbers ----------
    ParamSpec("noise_sigma_rad", [0.0, 0.0], "sensor: standard deviation of the white noise on each measured "
              "angle (alpha1, alpha2; gyrocompass alpha, beta), rad; independent between samples and angles",
              0.0, 0.1, length=2),
    ParamSpec("quantization_rad", 0.0, "sensor: quantisation step of the measured angles, rad (0: none); "
              "the reading is rounded to the nearest multiple", 0.0, 0.1),
    ParamSpec("bias_rad", [0.0, 0.0], "sensor: constant bias added to each measured angle, rad", -0.1, 0.1,
              length=2),
    ParamSpec("bias_random_walk", [0.0, 0.0], "sensor: density N of a random-walk bias on each measured "
              "angle, rad/sqrt(s): starts at 0, b(t + dt) = b(t) + N sqrt(dt) w, w ~ N(0, 1) (variance N^2 t)",
              0.0, 1e-3, length=2),
    ParamSpec("bias_instability", [0.0, 0.0], "sensor: standard deviation s of a first-order Gauss-Markov bias "
              "on each measured angle, rad (stationary: variance s^2, correlation exp(-dt / bias_correlation_s)); "
              "not IEEE's flat-floor bias instability coefficient", 0.0, 0.1, length=2),
    ParamSpec("bias_correlation_s", 3600.0, "sensor: correlation time T of the Gauss-Markov bias "
              "(bias_instability), s; positive (from 1 ms)", 1e-3, 1e9),
    ParamSpec("drop_probability", 0.0, "sensor: probability that a sample is lost (not published on "
              "/gyro/gimbal; /clock, /gyro/spin_axis and /gyro/gimbal_truth still are)", 0.0, 0.5),
    ParamSpec("drift_noise_density", 0.0, "random drift torque: density D of the white noise added to each of "
              "m11, m12, m21, m22 (torque^2 per unit tau: the integrated torque's variance grows as D tau), "
              "drawn constant over each sample interval with variance D / dtau; moves the true motion",
              0.0, 1e-3, models=("esg",)),
    ParamSpec("noise_seed", 0, "sensor: seed of the sensor's and the random torque's random streams "
              "(same seed and parameters: the same samples, bit for bit)", 0, 1_000_000_000, read_only=True),
    ParamSpec("publish_velocity", True, "publish JointState.velocity on /gyro/gimbal (the true rates, rad/s; "
              "the sensor model adds no rate noise); false: velocity is empty, as from a rig's encoders"),
    ParamSpec("publish_clock", True, "publish /clock (the samples' sim time); false: leave /clock to another "
              "simulator on the graph (several instruments, one /clock), the samples keep their own stamps",
              read_only=True),
    # -- gyrocompass, seed 002 ----------------------------------------------
    ParamSpec("gamma", 1.0, "gyrocompass: kinetic moment of the rotor, N m s", 1e-12, 1e12,
              read_only=True, models=("gyrocompass",)),
    ParamSpec("k", 0.0, "gyrocompass: pendulum coefficient k = p l, N m (0 with period_north_s > 0: "
              "k is set from the period)", 0.0, 1e12, models=("gyrocompass",)),
    ParamSpec("h", 0.0, "gyrocompass: damping coefficient h = p l l2 / l1, N m", 0.0, 1e12,
              models=("gyrocompass",)),
    ParamSpec("period_north_s", 0.0, "gyrocompass: undamped period about north, s; if > 0 it sets k "
              "(seed 002: T = 2 pi / sqrt((Gamma w' + k) w' / Gamma))", 0.0, 1e9,
              read_only=True, models=("gyrocompass",)),
    ParamSpec("alpha0_deg", 10.0, "gyrocompass: initial azimuth of the outer ring, degrees",
              -360.0, 360.0, read_only=True, models=("gyrocompass",)),
    ParamSpec("beta0_deg", 0.0, "gyrocompass: initial elevation of the spin axis, degrees",
              -90.0, 90.0, read_only=True, models=("gyrocompass",)),
)

_BY_NAME: Dict[str, ParamSpec] = {s.name: s for s in SIM_PARAMS}

#: Parameters that may change while a run goes on (torques, pacing, sensor levels): the ones not read-only.
RUNTIME_PARAMS = frozenset(s.name for s in SIM_PARAMS if not s.read_only)

#: rclpy's own parameter, which every node has
USE_SIM_TIME = ParamSpec("use_sim_time", False, "run on /clock instead of the system clock")


def check_value(name: str, value: Any, specs: Mapping[str, ParamSpec] = _BY_NAME) -> Optional[str]:
    spec = specs.get(name)
    if spec is None:
        return f"unknown parameter {name!r}"
    return spec.check(value)


def check_values(values: Mapping[str, Any], specs: Mapping[str, ParamSpec] = _BY_NAME) -> Optional[str]:
    """The first reason any of ``values`` is unacceptable, or ``None``."""
    for name, value in values.items():
        reason = check_value(name, value, specs)
        if reason:
            return reason
    return None


def resolve(overrides: Mapping[str, Any], specs: Sequence[ParamSpec] = SIM_PARAMS) -> Dict[str, Any]:
    """Defaults updated by ``overrides``, every value checked and coerced.

    Raises :class:`ParamsError` naming the first bad value.
    """
    table = {s.name: s for s in specs}
    reason = check_values(overrides, table)
    if reason:
        raise ParamsError(reason)
    out = {s.name: s.coerce(s.default) for s in specs}
    out.update({k: table[k].coerce(v) for k, v in overrides.items()})
    return out


def node_section(doc: Any, node: str, source: str) -> Dict[str, Any]:
    """The ``ros__parameters`` of ``node`` in a ROS params document.

    Accepts ``node``, ``/node``, ``/**/node`` (the node in any namespace, as
    the package's scenarios name it) and the wildcards ``/**`` and ``**`` as
    rcl does; a node's own section overrides a wildcard one.
    """
    if doc is None:
        return {}
    if not isinstance(doc, dict):
        raise ParamsError(f"{source}: expected a mapping of node names to ros__parameters, got {type(doc).__name__}")
    merged: Dict[str, Any] = {}
    for key in ("/**", "**", "/**/" + node, node, "/" + node):
        if key not in doc:
            continue
        section = doc[key]
        if not isinstance(section, dict) or "ros__parameters" not in section:
            raise ParamsError(f"{source}: section {key!r} has no 'ros__parameters' mapping")
        params = section["ros__parameters"]
        if params is None:
            continue
        if not isinstance(params, dict):
            raise ParamsError(f"{source}: {key}.ros__parameters must be a mapping, got {type(params).__name__}")
        for name, value in params.items():
            if value is None:
                raise ParamsError(f"{source}: {key}.ros__parameters.{name} has no value")
        merged.update(params)
    return merged


def check_document(doc: Any, source: str) -> None:
    """What rcl needs of the *whole* file, whichever node reads it: a mapping of node
    names (or namespaces) to ``ros__parameters`` mappings, with no value left empty."""
    if doc is None:
        return
    if not isinstance(doc, dict):
        raise ParamsError(f"{source}: expected a mapping of node names to ros__parameters, got {type(doc).__name__}")

    def walk(section: Any, where: str) -> None:
        if not isinstance(section, dict):
            raise ParamsError(f"{source}: {where} must be a mapping with ros__parameters, got {section!r}")
        if "ros__parameters" in section:
            params = section["ros__parameters"] or {}
            if not isinstance(params, dict):
                raise ParamsError(f"{source}: {where}.ros__parameters must be a mapping, got {type(params).__name__}")
            for name, value in params.items():
                if value is None:
                    raise ParamsError(f"{source}: {where}.ros__parameters.{name} has no value")
            return
        if not section:
            raise ParamsError(f"{source}: section {where!r} has no 'ros__parameters' mapping")
        for key, sub in section.items():
            if not isinstance(sub, dict):
                raise ParamsError(f"{source}: section {where!r} has no 'ros__parameters' mapping")
            walk(sub, f"{where}.{key}")  # a namespace

    for key, section in doc.items():
        walk(section, str(key))


def load_params_file(path: "str | Path", node: str = SIM_NODE,
                     specs: Sequence[ParamSpec] = SIM_PARAMS, strict: bool = True) -> Dict[str, Any]:
    """Read and check one node's parameters from a ROS 2 params file.

    Returns only the values the file sets (see :func:`resolve` for the full
    set).  Unknown names are refused when ``strict``.
    """
    path = Path(path)
    text = read_text(path, ParamsError, f"{path}: no such parameter file")
    try:
        doc = load_yaml(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ParamsError(f"{path}: not valid YAML{where}: {problem}") from None
    check_document(doc, str(path))
    values = node_section(doc, node, str(path))
    table = {s.name: s for s in specs}
    if strict:
        for name in values:
            if name not in table:
                raise ParamsError(f"{path}: unknown parameter {name!r} for node {node}")
    values = {k: v for k, v in values.items() if k in table}
    reason = check_values(values, table)
    if reason:
        raise ParamsError(f"{path}: {reason}")
    return values


def config_yaml(values: Mapping[str, Any]) -> str:
    """The full parameter set as a ROS params file (the inverse of :func:`load_params_file`):
    the simulator's /gyro/config, so that a bag's configuration replays as one."""
    return yaml.safe_dump({SIM_NODE: {"ros__parameters": dict(values)}}, sort_keys=False)


def spec_table(specs: Iterable[ParamSpec] = SIM_PARAMS) -> List[Tuple[str, str, str, str, str]]:
    """Rows ``(name, type, default, range, description)`` for documentation."""
    rows = []
    for s in specs:
        default = s.default if not isinstance(s.default, str) else s.default
        desc = s.description + (" (read-only)" if s.read_only else "")
        rows.append((s.name, s.kind, repr(default) if isinstance(default, str) else f"{default}", s.range_text(), desc))
    return rows
