"""The simulator node ``gyro_sim``: integrates a model and publishes it on sim time.

A thin adapter: parameters come from :data:`gyro_sim.params.SIM_PARAMS`, the command
line from :mod:`gyro_sim.sim_cli`, the physics from :mod:`gyro_sim.model`, and the start
gate, the acknowledgement window and pacing from :mod:`gyro_sim.flow_control` (wired to
rclpy by :mod:`gyro_sim.ros.flow`).  Its topics are relative names (:mod:`gyro_sim.topics`):
started in a namespace, the whole instrument is there.  It publishes ``/clock`` unless
``publish_clock`` is false (another simulator's on the graph: :mod:`gyro_sim.ros.clock_check`); sample ``i``
is stamped ``i * dt`` (never zero), with ``dt`` = one revolution (2 pi of
tau, a sidereal day) / ``samples_per_revolution``.

``gyro/gimbal`` carries what the sensor measures (:mod:`gyro_sim.model.sensor`); while any sensor
term is on, ``gyro/gimbal_truth`` carries the true angles of every sample beside it (same type, QoS
and stamp), and a dropped sample is published everywhere but on ``gyro/gimbal``.
"""

from __future__ import annotations

import sys
import time
from typing import Any, Dict, List, Optional, Sequence

import rclpy
from geometry_msgs.msg import Vector3Stamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from gyro_sim import sim_cli, topics
from gyro_sim.cli import fail, stop_signals
from gyro_sim.errors import GyroSimError, ParamsError
from gyro_sim.flow_control.gate import MatchWait, StartGate
from gyro_sim.flow_control.pacing import Pacer
from gyro_sim.flow_control.shortfall import describe, short_error
from gyro_sim.flow_control.window import SampleWindow
from gyro_sim.model.sensor import SensedStepper, sensor_active
from gyro_sim.model.stepper import make_stepper, sample_period_s
from gyro_sim.params import RUNTIME_PARAMS, SIM_NODE, SIM_PARAMS, config_yaml
from gyro_sim.ros.clock_check import ClockCheck
from gyro_sim.ros.flow import AckTracker, NodeGraph
from gyro_sim.ros.internals import log_at
from gyro_sim.ros.local import LocalBus, publisher_factory
from gyro_sim.ros.parameters import TypedParameters, check_parameters, coerced, descriptor
from gyro_sim.ros.qos import profile
from gyro_sim.ros.spinning import spin_until_done, teardown
from gyro_sim.stamps import to_time

__all__ = ["GyroSimNode", "main"]


#: Timer period when running as fast as allowed, s.
FAST_PERIOD_S = 0.001
#: The timer period before the first sample (the start gate), and the longest when paced, s
#: (:meth:`~gyro_sim.flow_control.pacing.Pacer.tick_period_s`: the samples due since the last
#: tick go out together).  A 1 ms timer costs half a core in rclpy's executor whether or not a
#: sample is due (a run paced at 50 samples/s: 11 CPU-s in 19 s, measured).
SLOW_PERIOD_S = 0.01
#: How long the last samples may take to reach every matched reader at exit, s.
DRAIN_TIMEOUT_S = 2.0


class GyroSimNode(Node):
    """Integrates the configured model and publishes /clock, gyro/gimbal, gyro/spin_axis, gyro/config
    (and gyro/gimbal_truth while a sensor term is on)."""

    def __init__(self, bus: Optional[LocalBus] = None, **kwargs: Any):
        """``bus``: nodes in this process get the samples directly too (:mod:`gyro_sim.ros.local`)."""
        created = time.monotonic()  # discovery starts with the node's participant (the start gate's t0)
        super().__init__(SIM_NODE, **kwargs)
        self._specs = {s.name: s for s in SIM_PARAMS}
        self._starting = True
        # Declared with their table's types; integers for doubles converted, other
        # types refused with the spec's reason (gyro_sim.ros.parameters.TypedParameters).
        TypedParameters(self, self._specs, self._validate)
        self.add_post_set_parameters_callback(self._apply)
        for spec in SIM_PARAMS:
            self.declare_parameter(spec.name, spec.default, descriptor(spec))
        self.values: Dict[str, Any] = {s.name: self.get_parameter(s.name).value for s in SIM_PARAMS}
        for name, spec in self._specs.items():
            self.values[name] = spec.coerce(self.values[name])
        try:
            self.stepper = SensedStepper(make_stepper(self.values), self.values)
        except (ValueError, GyroSimError) as exc:
            raise ParamsError(str(exc)) from None
        self._starting = False

        self.dt_s = sample_period_s(self.values)
        self.samples_per_revolution = int(self.values["samples_per_revolution"])
        #: the sample after which the run ends (None: until stopped)
        self.limit: Optional[int] = int(self.values["revolutions"]) * self.samples_per_revolution or None
        #: why the run ended early, if it did
        self.error: Optional[str] = None
        self.finished = Future()

        publisher = publisher_factory(self, bus)
        #: /clock, unless publish_clock is false (another simulator on the graph publishes it)
        self._pub_clock = publisher(ClockMsg, topics.CLOCK.name, profile(topics.CLOCK)) \
            if self.values["publish_clock"] else None
        self._pub_gimbal = publisher(JointState, topics.GIMBAL.name, profile(topics.GIMBAL))
        self._publisher = publisher
        #: /gyro/gimbal_truth, made when a sensor term is first on (a run without one has no such topic)
        self._pub_truth: Optional[Any] = None
        self._pub_axis = publisher(Vector3Stamped, topics.SPIN_AXIS.name, profile(topics.SPIN_AXIS))
        self._pub_config = publisher(String, topics.CONFIG.name, profile(topics.CONFIG))
        #: the graph as the flow control reads it, with our per-sample writers (the truth's joins when made)
        self._graph = NodeGraph(self, {pub.topic_name: pub for pub in (self._pub_clock, self._pub_gimbal,
                                                                        self._pub_axis) if pub is not None})
        self._clock_check = ClockCheck(self, self._graph) if self._pub_clock is not None else None
        self._acks = AckTracker(self, dt_ns=self.dt_s * 1e9, timeout_s=float(self.values["ack_timeout_s"]),
                                graph=self._graph)
        self._window = SampleWindow(self._acks, int(self.values["ack_window"]), self.dt_s)
        #: a new /gyro/gimbal_truth writer holds the samples until it has matched its readers
        self._truth_wait = MatchWait(self._graph, time.monotonic)
        #: acknowledgers that fell short or were dropped, by name (set when the run is done; AckLedger.short)
        self.short: Dict[str, Dict[str, Any]] = {}

        self._msg_clock = ClockMsg()
        self._msg_gimbal = JointState()
        self._msg_gimbal.header.frame_id = "gimbal_base"
        self._msg_gimbal.name = list(self.stepper.joint_names)
        self._msg_truth = JointState()
        self._msg_truth.header.frame_id = self._msg_gimbal.header.frame_id
        self._msg_truth.name = list(self.stepper.joint_names)
        self._msg_axis = Vector3Stamped()
        self._msg_axis.header.frame_id = self.stepper.frame_id

        self._publish_config()
        self._truth_if_sensing()
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._pacer = Pacer(float(self.values["real_time_factor"]), self.dt_s, time.monotonic)
        self._gate = StartGate(self._acks, self._graph, self.get_logger(), time.monotonic, t0_s=created,
                               discovery_wait_s=float(self.values["discovery_wait_s"]),
                               wait_for_ackers=int(self.values["wait_for_ackers"]),
                               acked_topic=self._pub_gimbal.topic_name)
        self._timer = self.create_timer(SLOW_PERIOD_S, self._tick, clock=self._wall)
        self.get_logger().info(
            f"{self.values['model']} model, {self.samples_per_revolution} samples per revolution "
            f"(dt = {self.dt_s:.3f} s sim), "
            + (f"{self.values['revolutions']} revolutions" if self.limit else "until stopped")
            + (f", real_time_factor {self.values['real_time_factor']:g}" if self.values["real_time_factor"] else
               ", as fast as acknowledging subscribers keep up"))

    @property
    def published(self) -> int:
        """Samples published so far (the last one's index)."""
        return self._window.published

    # -- parameters -------------------------------------------------------
    def _validate(self, params: List[Parameter]) -> SetParametersResult:
        result = check_parameters(params, self._specs, running=not self._starting, role="simulator")
        if result.successful and not self._starting:
            trial = dict(self.values)
            trial.update(coerced(params, self._specs))
            try:
                make_stepper(trial)  # cross-parameter consistency, e.g. a physical gyrocompass
            except (ValueError, GyroSimError) as exc:
                result.successful, result.reason = False, str(exc)
        return result

    def _apply(self, params: List[Parameter]) -> None:
        if self._starting:
            return
        changed = {k: v for k, v in coerced(params, self._specs).items() if k in RUNTIME_PARAMS}
        if not changed:
            return
        self.values.update(changed)
        self.stepper.set_values(changed)
        if "real_time_factor" in changed:
            self._pacer.set_factor(float(changed["real_time_factor"]))  # anchored anew at the current sample
            if self.published > 0:
                self._set_tick_period()
        self._publish_config()
        self._truth_if_sensing()
        self.get_logger().info("parameters changed at sample %d: %s" % (
            self.published, ", ".join(f"{k}={v}" for k, v in changed.items())))

    def _publish_config(self) -> None:
        self._pub_config.publish(String(data=config_yaml(self.values)))

    def _truth_if_sensing(self) -> None:
        """Once a sensor term is on, the truth goes out beside the measurement, from the next
        sample to the end of the run (also if the terms go back to zero: its topic stays whole)."""
        if self._pub_truth is None and sensor_active(self.values):
            self._pub_truth = self._publisher(JointState, topics.GIMBAL_TRUTH.name, profile(topics.GIMBAL_TRUTH))
            self._graph.writers[self._pub_truth.topic_name] = self._pub_truth
            self._truth_wait.start(self._pub_truth.topic_name)

    # -- publishing -------------------------------------------------------
    def _per_sample_topics(self) -> List[str]:
        """The per-sample topics in publishing order: /clock, /gyro/gimbal, the truth if made, /gyro/spin_axis."""
        return [pub.topic_name for pub in (self._pub_clock, self._pub_gimbal, self._pub_truth, self._pub_axis)
                if pub is not None]

    def _tick(self) -> None:
        if self.finished.done():
            return
        if self._clock_check is not None:
            self._clock_check.poll()
        if self.limit is not None and self.published >= self.limit:
            self._drain()
            return
        if self.published == 0:
            if not self._gate.check(self._per_sample_topics()):
                return
            self._set_tick_period()
        if not self._truth_wait.done():
            return
        n = self._pacer.limit(self._window.allowed(), self.published)
        if self.limit is not None:
            n = min(n, self.limit - self.published)
        try:
            for _ in range(max(0, n)):
                if self.limit is not None and self.published >= self.limit:
                    break  # a subscriber in this process stopped the run (gyro_sim.ros.local)
                self._step_and_publish()
        except GyroSimError as exc:  # the model cannot go on (e.g. a gyrocompass axis at the vertical)
            self.error = f"stopped at sample {self.published}: {exc}"
            self.get_logger().error(self.error)
            self.request_stop()

    def _set_tick_period(self) -> None:
        """The timer's period from the first sample on: as the pacing needs it."""
        period_ns = int(self._pacer.tick_period_s(FAST_PERIOD_S, SLOW_PERIOD_S, self._window.batch) * 1e9)
        if self._timer.timer_period_ns != period_ns:
            self._timer.timer_period_ns = period_ns

    def request_stop(self) -> None:
        """Publish no further sample; finish once the acknowledging subscribers have them all."""
        self.limit = self.published

    def _step_and_publish(self) -> None:
        stepper = self.stepper
        stepper.advance(self.dt_s)
        measured = stepper.measurement()
        t_ns = self._window.stamp_ns(self._window.sent(measured is not None))
        clock, gimbal, axis = self._msg_clock, self._msg_gimbal, self._msg_axis
        to_time(t_ns, clock.clock)
        to_time(t_ns, axis.header.stamp)
        velocities = list(stepper.velocities())
        v = axis.vector
        v.x, v.y, v.z = stepper.spin_axis()
        if self._pub_clock is not None:
            self._pub_clock.publish(clock)
        if measured is not None:
            to_time(t_ns, gimbal.header.stamp)
            gimbal.position = list(measured)
            # the sensor adds no rate noise: the true rates, or none as from a rig's encoders
            gimbal.velocity = velocities if self.values["publish_velocity"] else []
            self._pub_gimbal.publish(gimbal)
        if self._pub_truth is not None:
            truth = self._msg_truth
            to_time(t_ns, truth.header.stamp)
            truth.position = list(stepper.positions())
            truth.velocity = velocities
            self._pub_truth.publish(truth)
        self._pub_axis.publish(axis)

    def _drain(self) -> None:
        """After the last sample: finish once every acknowledging subscriber has the last one measured."""
        if not self._window.drained():
            return
        # What the acks do not cover (the other topics' last samples, and
        # non-acknowledging subscribers) must at least reach the readers'
        # caches before this process and its writers go away.
        deadline = time.monotonic() + DRAIN_TIMEOUT_S
        pubs = (self._pub_clock, self._pub_gimbal, self._pub_truth, self._pub_axis, self._pub_config)
        for pub in (p for p in pubs if p is not None):
            pub.wait_for_all_acked(Duration(seconds=max(0.0, deadline - time.monotonic())))
        self.get_logger().info(
            f"done: {self.published} samples ({self.published / self.samples_per_revolution:g} revolutions)")
        self._judge()
        self.finished.set_result(self.published)

    def _judge(self) -> None:
        """Who did not get every sample: :attr:`short`, and an error line for each (a warning for
        one dropped that caught up from its queue)."""
        self.short = self._window.short()
        for name, gap in self.short.items():
            log_at(self.get_logger(), "error" if gap["short"] else "warning", describe(name, gap))

    def cut_short(self) -> None:
        """The grace period after a stop signal ended (or a second signal came) before every
        acknowledger had the last sample: name those short, as at the end of a run."""
        if self.finished.done():
            return
        self.get_logger().warning(f"stopped at sample {self.published} before every acknowledger had it")
        self._judge()


def main(argv: Optional[Sequence[str]] = None) -> None:
    rclpy_args = sim_cli.parse_args(list(sys.argv[1:] if argv is None else argv))
    prog = sim_cli.PROG
    with stop_signals(restore=False) as stop:
        rclpy.init(args=rclpy_args, signal_handler_options=SignalHandlerOptions.NO)
        node = None
        try:
            try:
                node = GyroSimNode()
            except (rclpy.exceptions.ParameterException, ParamsError) as exc:
                fail(prog, str(exc))
            # SIGINT/SIGTERM: publish no more, let the acknowledging subscribers catch up, exit 0
            if not spin_until_done([node], node.finished.done, stop, on_stop=node.request_stop):
                node.cut_short()
        except ExternalShutdownException:
            pass
        finally:
            teardown([node])
    if node is not None and node.error:
        print(f"{prog}: error: {node.error}", file=sys.stderr)
        raise SystemExit(1)
    error = short_error(node.short) if node is not None else None
    if error:
        print(f"{prog}: error: {error}", file=sys.stderr)
        raise SystemExit(sim_cli.EXIT_SHORT)


if __name__ == "__main__":
    main()
