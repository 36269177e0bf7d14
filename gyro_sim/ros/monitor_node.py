"""The monitor node ``gyro_monitor``: a thin rclpy adapter around :class:`gyro_monitor.session.MonitorSession`.

Messages in, plain numbers to the session, its outputs out as messages:

* subscribes ``gyro/gimbal`` and ``gyro/config`` (latched: a monitor started
  late still learns the configuration); simulator parameters given to this
  node (``-p m21:=...``) override the configuration's;
* says "ready" once its outputs' writers have matched every reader the graph lists
  (:class:`gyro_sim.flow_control.gate.OutputsMatched`: a recorder records them whole);
* acknowledges every processed sample on ``gyro/ack`` (:class:`gyro_sim.ros.flow.Acker`),
  so the simulator never outruns it (in ``gyro_stack`` it gets the samples
  directly instead, :mod:`gyro_sim.ros.local`, and needs no acknowledgements);
* publishes ``gyro/cone_angle`` (one per sample), ``gyro/cone_angle_mean``
  (one per completed revolution), ``gyro/converged`` (latched, on change),
  ``/diagnostics`` (each revolution and every ``diagnostics_period_s`` of wall
  time) and ``gyro/markers`` (spin axis, Earth axis, predicted cones).

Its topics are relative names (:mod:`gyro_sim.topics`): in a namespace it reads and
acknowledges that instrument's, and its ``/diagnostics`` status carries its fully
qualified name.  Runs on sim time unless ``use_sim_time`` is given explicitly.

A rig's driver instead (parameter ``instrument``, a rig's instrument file, and
``joints``; ``gyro/gimbal`` remapped to the driver's JointState topic): the node
configures from the file (:class:`gyro_sim.rigdata.LiveRig`: nominal and unknown
torques as ``gyro_monitor --bag DIR --params FILE`` takes them, the nominal sample
period from the first messages' stamps), neither reads nor waits for
``gyro/config``, gaps are warnings, not errors (a rig drops samples), and the
fitted cycle refits in line, as offline (``fit_mode`` auto; a rig's revolution is a day).  It
acknowledges each message with the stamp it came with (a driver that stamps nothing: with its
arrival, :class:`~gyro_sim.rigdata.LiveRig`), so ``gyro_replay
--wait-for-ackers 1`` of a driver's bag loses nothing, while a driver, which reads
no acknowledgements, is never held back.  Once the topic has been quiet for
``idle_fit_s`` the fitted cycle is fitted to every sample so far: the answer
``gyro_monitor --bag`` gives on the same data.  Runs on the system clock unless
``use_sim_time`` is given (a driver publishes no ``/clock``).
"""

from __future__ import annotations

import copy
import math
import time
from typing import TYPE_CHECKING, Any, Callable, Dict, List, Optional, Tuple

from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, ColorRGBA, Float64, String
from visualization_msgs.msg import Marker, MarkerArray

from gyro_monitor.estimators import load_estimators
from gyro_monitor.params import MONITOR_NODE, MONITOR_PARAMS
from gyro_monitor.session import MonitorSession, Outputs
from gyro_monitor.verdict import Estimator, Verdict, format_value
from gyro_sim import topics
from gyro_sim.errors import ParamsError
from gyro_sim.flow_control.gate import OutputsMatched
from gyro_sim.params import SIM_PARAMS
from gyro_sim.ros import internals
from gyro_sim.ros.flow import Acker, NodeGraph, subscribe_draining
from gyro_sim.ros.local import LocalBus, publisher_factory
from gyro_sim.ros.parameters import TypedParameters, check_parameters, coerced, descriptor
from gyro_sim.ros.qos import profile
from gyro_sim.stamps import stamp_ns, to_time
from gyro_sim.topics import DATA_DEPTH

if TYPE_CHECKING:
    from gyro_sim.rigdata import Instrument, LiveRig

__all__ = ["GyroMonitorNode", "diagnostic_status"]

_SIM_NAMES = frozenset(s.name for s in SIM_PARAMS)


def diagnostic_status(verdict: Verdict, hardware_id: str = "gyro_sim", name: str = MONITOR_NODE) -> DiagnosticStatus:
    """The verdict as a ``/diagnostics`` status named ``name`` (:func:`gyro_sim.topics.status_name`)."""
    status = DiagnosticStatus()
    status.level = bytes([verdict.level])
    status.name = name
    status.message = verdict.message
    status.hardware_id = hardware_id
    status.values = [KeyValue(key=k, value=format_value(v)) for k, v in verdict.values.items()]
    return status


class GyroMonitorNode(Node, Outputs):
    """Feeds gyro/gimbal to a :class:`~gyro_monitor.session.MonitorSession` and publishes what it says."""

    def __init__(self, bus: Optional[LocalBus] = None, fit_lag: Optional[int] = None,
                 observe: Optional[Callable[[int, Tuple[float, ...], Any], None]] = None, **kwargs: Any):
        """``bus``: take the simulator's messages from it and publish through it
        (:mod:`gyro_sim.ros.local`, one process); no acknowledgements are needed then.
        ``fit_lag``: the fitted cycle's worker in lockstep (:mod:`gyro_monitor.background`).
        ``observe``: the session's observer of every sample it takes (``gyro_stack``'s figure)."""
        load_estimators()  # before the node is on the graph, as an import at the top would be
        created = time.monotonic()  # discovery starts with the node's participant (OutputsMatched's t0)
        super().__init__(MONITOR_NODE, **kwargs)
        # Sim time by default: the stamps are sim time and timers should follow /clock.
        overrides = internals.parameter_overrides(self)  # what --ros-args / params files set
        rig = "instrument" in overrides and bool(overrides["instrument"].value)
        if "use_sim_time" not in overrides:  # a driver's topic comes with no /clock
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, not rig)])
        self._specs = {s.name: s for s in MONITOR_PARAMS}
        declared = False  # read-only parameters (instrument, joints) are set at start-up only
        TypedParameters(self, self._specs, lambda params: check_parameters(params, self._specs, running=declared,
                                                                           role="monitor"))
        self.add_post_set_parameters_callback(self._apply)
        for spec in MONITOR_PARAMS:
            self.declare_parameter(spec.name, spec.default, descriptor(spec))
        declared = True
        options = {s.name: s.coerce(self.get_parameter(s.name).value) for s in MONITOR_PARAMS}
        # simulator parameters given to this node override the configuration's (ParamsError names a bad one)
        own = {name: p.value for name, p in overrides.items() if name in _SIM_NAMES}
        # live: nothing may be lost, so a gap is an ERROR on /diagnostics (MonitorSession), but for a
        # rig's driver, whose sensor drops samples; the fitted cycle refits on another core, but for a
        # rig's, whose revolution is a day: in line, as offline, so each revolution is judged on its own fit
        feed = _rig_feed(options, own, bus)
        self.session = MonitorSession(options, own, outputs=self, pending_limit=DATA_DEPTH,
                                      gaps_are_errors=feed is None, background_ok=feed is None, fit_lag=fit_lag,
                                      observe=observe)
        #: a rig driver's topic into the session, or None (the simulator's)
        self.rig: Optional["LiveRig"] = None
        if feed is not None:
            from gyro_sim.rigdata import LiveRig

            self.rig = LiveRig(self.session, *feed)
        self._last_arrival = time.monotonic()
        self._unfitted = False  # samples came since the last fit of every sample (rig: idle_fit_s)

        publisher = publisher_factory(self, bus)
        self._pub_cone = publisher(Float64, topics.CONE_ANGLE.name, profile(topics.CONE_ANGLE))
        self._pub_mean = publisher(Float64, topics.CONE_ANGLE_MEAN.name, profile(topics.CONE_ANGLE_MEAN))
        self._pub_conv = publisher(Bool, topics.CONVERGED.name, profile(topics.CONVERGED))
        self._pub_diag = publisher(DiagnosticArray, topics.DIAGNOSTICS.name, profile(topics.DIAGNOSTICS))
        self._pub_markers = publisher(MarkerArray, topics.MARKERS.name, profile(topics.MARKERS))
        self._gimbal_sub = None
        # ready to be waited for once gyro/gimbal has matched a publisher and the outputs every reader
        # the graph lists for them, so that a recorder started first records them whole (gyro_sim.flow_control)
        self.acker = None
        if bus is None:
            outputs = NodeGraph(self, {p.topic_name: p for p in (self._pub_cone, self._pub_mean, self._pub_conv,
                                                                  self._pub_markers)})
            self._outputs = OutputsMatched(outputs, list(outputs.writers), time.monotonic, t0_s=created)
            self.acker = Acker(self, ready=lambda: [
                self._gimbal_sub.get_publisher_count() if self._gimbal_sub else 0, int(self._outputs.ready())])
        # Wall-clock timers: diagnostics must flow while sim time stands still.
        self._t_start = time.monotonic()
        self._diag_timer = self._make_timer(options["diagnostics_period_s"])
        own_text = self.session.own_values
        if self.rig is not None:
            self.get_logger().info(f"monitoring {self.resolve_topic_name(topics.GIMBAL.name)} (joints "
                                   f"{', '.join(self.rig.joints)}) with the instrument {self.rig.instrument.source}")
        else:
            self.get_logger().info(f"waiting for {self.resolve_topic_name(topics.CONFIG.name)} and "
                                   f"{self.resolve_topic_name(topics.GIMBAL.name)}"
                                   + (f" (own overrides: {own_text})" if own_text else ""))
        if bus is None:
            if self.rig is None:
                self.create_subscription(String, topics.CONFIG.name, self._on_config, profile(topics.CONFIG))
            self._gimbal_sub = subscribe_draining(self, JointState, topics.GIMBAL.name,
                                                  self._on_gimbal, profile(topics.GIMBAL))
        else:  # last: a latched configuration already on the bus comes at once
            bus.subscribe(self, topics.CONFIG.name, self._on_config)
            bus.subscribe(self, topics.GIMBAL.name, self._on_gimbal)

    def destroy_node(self) -> None:
        self.session.close()  # the fitted cycle's worker process, if any
        super().destroy_node()

    # -- what the session holds ---------------------------------------------
    @property
    def estimator(self) -> Optional[Estimator]:
        return self.session.estimator

    @property
    def options(self) -> Dict[str, Any]:
        return self.session.options

    @property
    def samples_received(self) -> int:
        return self.session.samples_received

    @property
    def gimbal_topic(self) -> str:
        """The samples' topic, resolved and remapped (a driver's, for a rig)."""
        return self.resolve_topic_name(topics.GIMBAL.name)

    # -- parameters -------------------------------------------------------
    def _make_timer(self, period_s: float):
        return self.create_timer(period_s, self._on_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _apply(self, params: List[Parameter]) -> None:
        changed = coerced(params, self._specs)
        if not changed or not hasattr(self, "session"):
            return  # the declarations in __init__
        self.session.set_options(changed)
        if "diagnostics_period_s" in changed:
            self.destroy_timer(self._diag_timer)
            self._diag_timer = self._make_timer(changed["diagnostics_period_s"])

    # -- messages in --------------------------------------------------------
    def _on_config(self, msg: String) -> None:
        self.session.on_config(msg.data)

    def _on_gimbal(self, msg: JointState, info: Optional[Dict[str, Any]] = None) -> None:
        if self.rig is None:
            self.session.on_sample(stamp_ns(msg.header.stamp), msg.name, msg.position)
            return
        self._last_arrival, self._unfitted = time.monotonic(), True
        # its arrival (system clock): the time of a driver that stamps nothing (LiveRig)
        self.rig.on_message(stamp_ns(msg.header.stamp), msg.name, msg.position,
                            None if info is None else int(info["received_timestamp"]))

    def _on_timer(self) -> None:
        if self.rig is not None:
            self._match_driver()
            if self._unfitted and time.monotonic() - self._last_arrival >= self.session.options["idle_fit_s"]:
                self._unfitted = False
                if not self.rig.configured:  # fewer than LiveRig's PERIOD_SAMPLES came
                    self.rig.configure()
                self.session.finish()  # publishes the verdict
                return
            self.session.publish_verdict()
            return
        if self.session.estimator is None:
            waited = time.monotonic() - self._t_start
            if waited >= self.session.options["config_timeout_s"]:
                self.get_logger().warning(
                    f"no {self.resolve_topic_name(topics.CONFIG.name)} after {waited:.1f} s: "
                    "using the simulator's defaults and this node's own "
                    "parameters")
                self.session.configure_defaults()
            return
        self.session.publish_verdict()

    def _match_driver(self) -> None:
        """A driver that publishes best effort (``SensorDataQoS``) never matches a reliable reader: once
        one is on the graph, read best effort, as rosbag2's recorder and ``ros2 topic echo`` adapt to
        the offers (a sample lost in transport is then a gap).  Once switched, it stays."""
        sub = self._gimbal_sub
        if sub is None or sub.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT:
            return
        topic = sub.topic_name
        offers = [info.qos_profile.reliability for info in self.get_publishers_info_by_topic(topic)]
        if ReliabilityPolicy.BEST_EFFORT not in offers:
            return
        self.destroy_subscription(sub)
        qos = copy.copy(profile(topics.GIMBAL))  # the samples' profile, but for its reliability
        qos.reliability = ReliabilityPolicy.BEST_EFFORT
        self._gimbal_sub = subscribe_draining(self, JointState, topics.GIMBAL.name, self._on_gimbal, qos)
        self.get_logger().warning(f"a publisher on {topic} offers best effort: reading it best effort "
                                  "(a sample lost in transport is counted as a gap)")

    # -- the session's outputs ------------------------------------------------
    def processed(self, t_ns: int) -> None:
        if self.acker is not None:
            self.acker.processed(t_ns if self.rig is None else self.rig.stamp_ns(t_ns))

    def cone_angle(self, t_ns: int, rad: float) -> None:
        self._pub_cone.publish(Float64(data=rad))

    def revolution_mean(self, t_ns: int, rad: float) -> None:
        self._pub_mean.publish(Float64(data=rad))

    def converged(self, flag: bool, verdict: Verdict) -> None:
        self._pub_conv.publish(Bool(data=flag))
        self.get_logger().info(f"{verdict.state}: {verdict.message}")

    def log(self, level: str, text: str) -> None:
        internals.log_at(self.get_logger(), level, text)

    def verdict(self, verdict: Verdict, estimator: Estimator, t_ns: int) -> None:
        # stamped with the last sample's sim time (never zero): nothing before the first one
        if self.rig is not None:
            t_ns = self.rig.stamp_ns(t_ns)
        t_ns = t_ns or self.get_clock().now().nanoseconds
        if t_ns <= 0:
            return
        array = DiagnosticArray()
        to_time(t_ns, array.header.stamp)
        array.status = [diagnostic_status(verdict, name=topics.status_name(self.get_namespace(), MONITOR_NODE))]
        self._pub_diag.publish(array)
        self._publish_markers(array.header.stamp, estimator)

    def _publish_markers(self, stamp, est: Estimator) -> None:
        markers: List[Marker] = []
        k = est.spin_axis()
        if k is not None:
            markers.append(_arrow(0, stamp, k, ColorRGBA(r=1.0, g=0.6, b=0.0, a=1.0), "spin axis"))
        markers.append(_arrow(1, stamp, (0.0, 0.0, 1.2), ColorRGBA(r=0.3, g=0.3, b=1.0, a=1.0), "earth axis"))
        cycles = est.marker_cycles()
        mid = 2
        for c in cycles:
            if c.kind == "exact":
                colour = ColorRGBA(r=0.0, g=0.8, b=0.0, a=1.0) if c.stable else ColorRGBA(r=0.9, g=0.0, b=0.0, a=1.0)
                markers.append(_cone_circle(mid, stamp, c.rho_deg, colour, "exact cycle", 0.01))
            else:
                markers.append(_cone_circle(mid, stamp, c.rho_deg, ColorRGBA(r=0.6, g=0.6, b=0.6, a=0.8),
                                            "first-order cycle", 0.005))
            mid += 1
        # clear circles left over from an earlier configuration (a no-op where there were none)
        for stale in range(mid, mid + 4):
            m = Marker(ns="gyro_monitor", id=stale, action=Marker.DELETE)
            m.header.frame_id = "earth"
            m.header.stamp = stamp
            markers.append(m)
        self._pub_markers.publish(MarkerArray(markers=markers))


def _rig_feed(options: Dict[str, Any], own: Dict[str, Any], bus: Optional[LocalBus]
              ) -> Optional[Tuple["Instrument", Tuple[str, ...]]]:
    """The instrument and joints of a rig's driver (parameters ``instrument`` and ``joints``), or None;
    ParamsError (one line) for a file that cannot be read or joints that are not two names."""
    path, joints = options["instrument"], tuple(options["joints"])
    if not path:
        if joints:
            raise ParamsError(f"joints {', '.join(joints)}: give the instrument too (-p instrument:=FILE): "
                              "the joints are a rig driver's; /gyro/gimbal's are alpha1, alpha2")
        return None
    if bus is not None:
        raise ParamsError("instrument: a rig's driver feeds this monitor, not gyro_stack's simulator")
    if own:
        raise ParamsError(f"instrument: the instrument file gives the gyroscope's parameters, not this node "
                          f"(got {', '.join(own)})")
    # the rig readers bring rosbags and pyarrow (0.6 s): imported for a rig's monitor only
    from gyro_sim.rigdata import load_instrument
    from gyro_sim.rigdata.foreign_bag import DEFAULT_JOINTS

    if joints and len(joints) != 2:
        raise ParamsError(f"joints must name two joints, the outer and the inner ring, got {len(joints)}: "
                          f"{', '.join(joints)}")
    return load_instrument(path), joints or DEFAULT_JOINTS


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
