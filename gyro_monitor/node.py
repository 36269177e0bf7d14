"""The monitor node ``gyro_monitor``: a thin rclpy adapter around the estimator.

Messages in, plain numbers to :func:`gyro_monitor.verdict.make_estimator`'s
estimator, its verdict out:

* subscribes ``/gyro/gimbal`` (DATA_QOS) and ``/gyro/config`` (LATCHED_QOS: a
  monitor started late still learns the configuration); simulator parameters
  given to this node (``-p m21:=...``) override the configuration's;
* acknowledges every processed sample on ``/gyro/ack`` (:class:`gyro_sim.flow.Acker`),
  so the simulator never outruns it (in ``gyro_stack`` it gets the samples
  directly instead, :mod:`gyro_sim.local`, and needs no acknowledgements);
* publishes ``/gyro/cone_angle`` (one per sample), ``/gyro/cone_angle_mean``
  (one per completed revolution), ``/gyro/converged`` (latched, on change),
  ``/diagnostics`` (each revolution and every ``diagnostics_period_s`` of wall
  time) and ``/gyro/markers`` (spin axis, Earth axis, predicted cones).

Runs on sim time unless ``use_sim_time`` is given explicitly.
"""

from __future__ import annotations

import math
import time
from collections import deque
from typing import Any, Deque, Dict, List, Optional, Tuple

import yaml
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, ColorRGBA, Float64, String
from visualization_msgs.msg import Marker, MarkerArray

from gyro_sim.errors import GyroSimError
from gyro_sim.flow import DATA_DEPTH, DATA_QOS, LATCHED_QOS, Acker, stamp_ns, subscribe_draining, to_time
from gyro_sim.local import LocalBus, publisher_factory
from gyro_sim.params import SIM_NODE, SIM_PARAMS, node_section, resolve
from gyro_sim.sim_node import TOPIC_CONFIG, TOPIC_GIMBAL, descriptor

from .params import MONITOR_NODE, MONITOR_PARAMS
from .verdict import Estimator, Verdict, make_estimator

__all__ = ["GyroMonitorNode", "TOPIC_CONE_ANGLE", "TOPIC_CONE_ANGLE_MEAN", "TOPIC_CONVERGED", "TOPIC_DIAGNOSTICS",
           "TOPIC_MARKERS", "diagnostic_status", "format_value", "parse_config", "positions_of"]

TOPIC_CONE_ANGLE = "/gyro/cone_angle"
TOPIC_CONE_ANGLE_MEAN = "/gyro/cone_angle_mean"
TOPIC_CONVERGED = "/gyro/converged"
TOPIC_DIAGNOSTICS = "/diagnostics"
TOPIC_MARKERS = "/gyro/markers"
#: joint names per model, in the order the estimator wants them
JOINTS = {"esg": ("alpha1", "alpha2"), "gyrocompass": ("alpha", "beta")}
_SIM_SPECS = {s.name: s for s in SIM_PARAMS}


def format_value(value: Any) -> str:
    """A diagnostics value as text: floats with 10 significant digits (angles stay exact to 1e-8 deg)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.10g}"
    return str(value)


def diagnostic_status(verdict: Verdict, hardware_id: str = "gyro_sim") -> DiagnosticStatus:
    status = DiagnosticStatus()
    status.level = bytes([verdict.level])
    status.name = MONITOR_NODE
    status.message = verdict.message
    status.hardware_id = hardware_id
    status.values = [KeyValue(key=k, value=format_value(v)) for k, v in verdict.values.items()]
    return status


def parse_config(text: str) -> Dict[str, Any]:
    """The simulator's parameters from a /gyro/config YAML (a ROS params file for node gyro_sim)."""
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise GyroSimError(f"/gyro/config is not valid YAML: {str(exc).splitlines()[0]}") from None
    values = node_section(doc, SIM_NODE, "/gyro/config")
    return {k: v for k, v in values.items() if k in _SIM_SPECS}


def positions_of(msg: JointState, joints: Tuple[str, str]) -> Tuple[float, ...]:
    """The two joint positions by name (in the message's order when the names are absent)."""
    names = list(msg.name)
    pos = list(msg.position)
    if names and all(j in names for j in joints) and len(pos) == len(names):
        return tuple(pos[names.index(j)] for j in joints)
    return tuple(pos[:2])


class GyroMonitorNode(Node):
    """Feeds /gyro/gimbal to the estimator and publishes its verdict."""

    def __init__(self, bus: Optional[LocalBus] = None, **kwargs: Any):
        """``bus``: take the simulator's messages from it and publish through it
        (:mod:`gyro_sim.local`, one process); no acknowledgements are needed then."""
        super().__init__(MONITOR_NODE, **kwargs)
        # Sim time by default: the stamps are sim time and timers should follow /clock.
        overrides = getattr(self, "_parameter_overrides", {})  # what --ros-args / params files set
        if "use_sim_time" not in overrides:
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])
        self._specs = {s.name: s for s in MONITOR_PARAMS}
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        for spec in MONITOR_PARAMS:
            self.declare_parameter(spec.name, spec.default, descriptor(spec))
        self.options: Dict[str, Any] = {s.name: s.coerce(self.get_parameter(s.name).value) for s in MONITOR_PARAMS}
        # simulator parameters given to this node override the configuration's
        self.own_values: Dict[str, Any] = {}
        for name, p in overrides.items():
            spec = _SIM_SPECS.get(name)
            if spec is None:
                continue
            reason = spec.check(p.value)
            if reason:
                raise GyroSimError(reason)
            self.own_values[name] = spec.coerce(p.value)

        self.estimator: Optional[Estimator] = None
        self.values: Optional[Dict[str, Any]] = None
        self.samples_received = 0
        self._pending: Deque[Tuple[int, Tuple[float, ...]]] = deque(maxlen=DATA_DEPTH)
        self._dropped_before_config = 0
        self._revs = 0
        self._converged: Optional[bool] = None
        self._last_ns = 0
        self._joints = JOINTS["esg"]

        publisher = publisher_factory(self, bus)
        self._pub_cone = publisher(Float64, TOPIC_CONE_ANGLE, DATA_QOS)
        self._pub_mean = publisher(Float64, TOPIC_CONE_ANGLE_MEAN, DATA_QOS)
        self._pub_conv = publisher(Bool, TOPIC_CONVERGED, LATCHED_QOS)
        self._pub_diag = publisher(DiagnosticArray, TOPIC_DIAGNOSTICS, 10)
        self._pub_markers = publisher(MarkerArray, TOPIC_MARKERS, 10)
        self.acker = Acker(self) if bus is None else None
        # Wall-clock timers: diagnostics must flow while sim time stands still.
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._t_start = time.monotonic()
        self._diag_timer = self.create_timer(self.options["diagnostics_period_s"], self._on_timer, clock=wall)
        self.get_logger().info("waiting for /gyro/config and /gyro/gimbal"
                               + (f" (own overrides: {self.own_values})" if self.own_values else ""))
        if bus is None:
            self.create_subscription(String, TOPIC_CONFIG, self._on_config, LATCHED_QOS)
            subscribe_draining(self, JointState, TOPIC_GIMBAL, lambda msg, _info: self._on_gimbal(msg), DATA_QOS)
        else:  # last: a latched configuration already on the bus comes at once
            bus.subscribe(self, TOPIC_CONFIG, self._on_config)
            bus.subscribe(self, TOPIC_GIMBAL, self._on_gimbal)

    # -- parameters -------------------------------------------------------
    def _validate(self, params: List[Parameter]) -> SetParametersResult:
        result = SetParametersResult(successful=True)
        for p in params:
            spec = self._specs.get(p.name)
            if spec is None:
                continue  # use_sim_time and rclpy's own
            reason = spec.check(p.value)
            if reason:
                result.successful, result.reason = False, reason
                return result
        return result

    def _apply(self, params: List[Parameter]) -> None:
        changed = {p.name: self._specs[p.name].coerce(p.value) for p in params if p.name in self._specs}
        if not changed or not hasattr(self, "options"):
            return
        self.options.update(changed)
        if "diagnostics_period_s" in changed and hasattr(self, "_diag_timer"):
            self.destroy_timer(self._diag_timer)
            self._diag_timer = self.create_timer(changed["diagnostics_period_s"], self._on_timer,
                                                 clock=Clock(clock_type=ClockType.STEADY_TIME))
        set_options = getattr(self.estimator, "set_options", None)
        if set_options is not None:
            set_options(self.options)

    # -- configuration ----------------------------------------------------
    def _on_config(self, msg: String) -> None:
        try:
            values = parse_config(msg.data)
            values.update(self.own_values)
            values = resolve(values)
        except GyroSimError as exc:
            self.get_logger().error(f"ignoring /gyro/config: {exc}")
            return
        self._configure(values, "from /gyro/config")

    def _configure(self, values: Dict[str, Any], source: str) -> None:
        old = self.values
        if self.estimator is not None and old is not None and old.get("model") == values["model"] \
                and hasattr(self.estimator, "set_values"):
            if values != old:
                self.estimator.set_values(values)  # type: ignore[attr-defined]
                self.get_logger().info("configuration changed: " + ", ".join(
                    f"{k}={values[k]}" for k in values if values[k] != old.get(k)))
        else:
            t0 = time.monotonic()
            try:
                self.estimator = make_estimator(values, self.options)
            except (ValueError, GyroSimError) as exc:
                self.get_logger().error(f"cannot monitor this configuration: {exc}")
                return
            self._revs = 0
            self.get_logger().info(f"monitoring the {values['model']} model {source} "
                                   f"(predictions in {time.monotonic() - t0:.1f} s)")
        self.values = values
        self._joints = JOINTS.get(values["model"], JOINTS["esg"])
        while self._pending:
            self._process(*self._pending.popleft())
        self._publish_verdict()

    # -- samples ----------------------------------------------------------
    def _on_gimbal(self, msg: JointState) -> None:
        self.samples_received += 1
        t_ns = stamp_ns(msg.header.stamp)
        if self.estimator is None:
            if len(self._pending) == self._pending.maxlen:
                self._dropped_before_config += 1
            self._pending.append((t_ns, positions_of(msg, self._joints)))
            return
        self._process(t_ns, positions_of(msg, self._joints))

    def _process(self, t_ns: int, positions: Tuple[float, ...]) -> None:
        est = self.estimator
        counters = getattr(est, "counters", None)
        used = counters.get("samples_used") if isinstance(counters, dict) else None
        est.update(t_ns, positions)  # type: ignore[arg-type]
        accepted = used is None or counters.get("samples_used") != used
        if accepted:
            self._last_ns = t_ns
            self._pub_cone.publish(Float64(data=math.radians(est.instantaneous_deg())))
        revs = getattr(est, "revolutions", None)
        if isinstance(revs, int) and revs != self._revs:
            self._revs = revs
            self._on_revolution()
        if self.acker is not None:
            self.acker.processed(t_ns)

    def _on_revolution(self) -> None:
        est = self.estimator
        history = getattr(est, "history", None)
        mean = history[-1].mean_rho_deg if history else getattr(est, "rho_mean_deg", None)
        if mean is not None:
            self._pub_mean.publish(Float64(data=math.radians(mean)))
        self._publish_verdict()

    # -- verdict out ------------------------------------------------------
    def _on_timer(self) -> None:
        if self.estimator is None:
            waited = time.monotonic() - self._t_start
            if waited >= self.options["config_timeout_s"]:
                self.get_logger().warning(
                    f"no /gyro/config after {waited:.1f} s: using the simulator's defaults and this node's own "
                    "parameters")
                self._configure(resolve(dict(self.own_values)), "from defaults and own parameters")
            return
        revs = getattr(self.estimator, "revolutions", None)
        if revs is None:  # an estimator without the attribute: ask its summary, once a period
            revs = self.estimator.summary().get("revolutions")
            if revs != self._revs:
                self._revs = revs
                mean = self.estimator.summary().get("rho_mean_deg")
                if mean is not None:
                    self._pub_mean.publish(Float64(data=math.radians(mean)))
        self._publish_verdict()

    def _stamp(self, msg_stamp) -> bool:
        """Stamp with the last sample's sim time (never zero): False if there is none yet."""
        t_ns = self._last_ns or self.get_clock().now().nanoseconds
        if t_ns <= 0:
            return False
        to_time(t_ns, msg_stamp)
        return True

    def _publish_verdict(self) -> None:
        est = self.estimator
        if est is None:
            return
        verdict = est.verdict()
        if verdict.converged != self._converged:
            self._converged = verdict.converged
            self._pub_conv.publish(Bool(data=verdict.converged))
            self.get_logger().info(f"{verdict.state}: {verdict.message}")
        array = DiagnosticArray()
        if not self._stamp(array.header.stamp):
            return
        array.status = [diagnostic_status(verdict)]
        self._pub_diag.publish(array)
        self._publish_markers(array.header.stamp)

    def _publish_markers(self, stamp) -> None:
        est = self.estimator
        markers: List[Marker] = []
        axis = getattr(est, "spin_axis", None)
        k = axis() if callable(axis) else None
        if k is not None:
            markers.append(_arrow(0, stamp, k, ColorRGBA(r=1.0, g=0.6, b=0.0, a=1.0), "spin axis"))
        markers.append(_arrow(1, stamp, (0.0, 0.0, 1.2), ColorRGBA(r=0.3, g=0.3, b=1.0, a=1.0), "earth axis"))
        predictions = getattr(est, "predictions", None)
        if predictions is not None:
            mid = 2
            for c in predictions.exact or ():
                colour = ColorRGBA(r=0.0, g=0.8, b=0.0, a=1.0) if c.stable else ColorRGBA(r=0.9, g=0.0, b=0.0, a=1.0)
                markers.append(_cone_circle(mid, stamp, c.mean_rho_deg, colour, "exact cycle", 0.01))
                mid += 1
            for c in predictions.first_order:
                markers.append(_cone_circle(mid, stamp, c.rho_deg, ColorRGBA(r=0.6, g=0.6, b=0.6, a=0.8),
                                            "first-order cycle", 0.005))
                mid += 1
            # clear circles left over from an earlier configuration
            for stale in range(mid, mid + 4):
                m = Marker(ns="gyro_monitor", id=stale, action=Marker.DELETE)
                m.header.frame_id = "earth"
                m.header.stamp = stamp
                markers.append(m)
        self._pub_markers.publish(MarkerArray(markers=markers))


def _arrow(mid: int, stamp, tip, colour: ColorRGBA, text: str) -> Marker:
    m = Marker(ns="gyro_monitor", id=mid, type=Marker.ARROW, action=Marker.ADD)
    m.header.frame_id = "earth"
    m.header.stamp = stamp
    m.points = [Point(x=0.0, y=0.0, z=0.0), Point(x=float(tip[0]), y=float(tip[1]), z=float(tip[2]))]
    m.scale.x, m.scale.y, m.scale.z = 0.02, 0.05, 0.1  # shaft and head diameters, head length
    m.color = colour
    m.pose.orientation.w = 1.0
    m.lifetime = Duration()
    m.text = text
    return m


def _cone_circle(mid: int, stamp, rho_deg: float, colour: ColorRGBA, text: str, width: float) -> Marker:
    """The unit-sphere circle at cone angle rho about Earth's axis: where the spin axis runs on that cycle."""
    m = Marker(ns="gyro_monitor", id=mid, type=Marker.LINE_STRIP, action=Marker.ADD)
    m.header.frame_id = "earth"
    m.header.stamp = stamp
    rho = math.radians(rho_deg)
    r, z = math.sin(rho), math.cos(rho)
    m.points = [Point(x=r * math.cos(a), y=r * math.sin(a), z=z)
                for a in (2 * math.pi * i / 72 for i in range(73))]
    m.scale.x = width
    m.color = colour
    m.pose.orientation.w = 1.0
    m.text = text
    return m
