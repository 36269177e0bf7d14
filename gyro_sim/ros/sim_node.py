"""The simulator node ``gyro_sim``: integrates a model and publishes it on sim time.

A thin adapter: parameters come from :data:`gyro_sim.params.SIM_PARAMS`,
the physics from :mod:`gyro_sim.model`, and pacing from
:mod:`gyro_sim.ros.flow`.  It is the only ``/clock`` publisher; sample ``i``
is stamped ``i * dt`` (never zero), with ``dt`` = one revolution (2 pi of
tau, a sidereal day) / ``samples_per_revolution``.

``/gyro/gimbal`` carries what the sensor measures (:mod:`gyro_sim.model.sensor`); while any sensor
term is on, ``/gyro/gimbal_truth`` carries the true angles of every sample beside it (same type, QoS
and stamp), and a dropped sample is published everywhere but on ``/gyro/gimbal``.
"""

from __future__ import annotations

import bisect
import sys
import time
from typing import Any, Dict, List, Optional, Sequence

import rclpy
import yaml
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

from gyro_sim import topics
from gyro_sim.cli import ArgumentParser, check_params_files, fail, ros_args_split, stop_signals
from gyro_sim.errors import GyroSimError, ParamsError
from gyro_sim.model.sensor import SensedStepper, sensor_active
from gyro_sim.model.stepper import make_stepper, sample_period_s, sample_stamp_ns
from gyro_sim.params import RUNTIME_PARAMS, SIM_NODE, SIM_PARAMS
from gyro_sim.ros.flow import ACK_TOPIC, UNKNOWN_NODE, AckTracker
from gyro_sim.ros.local import LocalBus, publisher_factory
from gyro_sim.ros.parameters import TypedParameters, check_parameters, coerced, descriptor
from gyro_sim.ros.qos import profile
from gyro_sim.ros.spinning import spin_until_done, teardown
from gyro_sim.stamps import to_time

__all__ = ["GyroSimNode", "main", "config_yaml", "short_error", "EXIT_SHORT"]


#: Samples published per timer callback at most, so that acknowledgements
#: (and, in one process, the subscribers) get the executor between batches.
BATCH = 50
#: Timer period when running as fast as allowed, s.
FAST_PERIOD_S = 0.001
#: How long the last samples may take to reach every matched reader at exit, s.
DRAIN_TIMEOUT_S = 2.0
#: How long the samples wait, at most, for a new /gyro/gimbal_truth publisher to match the
#: subscriptions the graph lists for it (one that never matches, e.g. transient local, does not hold the run), s.
TRUTH_MATCH_TIMEOUT_S = 2.0
#: Exit status of a run after which an acknowledging subscriber had not processed every sample
#: it was sent (named in the log; :meth:`GyroSimNode.short_acknowledgers`).
EXIT_SHORT = 3
#: After ``discovery_wait_s``, how much longer the first sample waits for discovered
#: plain subscribers to be matched, s (acknowledging ones are waited for however long).
MATCH_GRACE_S = 1.0


def config_yaml(values: Dict[str, Any]) -> str:
    """The full parameter set as a ROS params file: a bag's /gyro/config replays as one."""
    return yaml.safe_dump({SIM_NODE: {"ros__parameters": values}}, sort_keys=False)


class GyroSimNode(Node):
    """Integrates the configured model and publishes /clock, /gyro/gimbal, /gyro/spin_axis, /gyro/config
    (and /gyro/gimbal_truth while a sensor term is on)."""

    def __init__(self, bus: Optional[LocalBus] = None, **kwargs: Any):
        """``bus``: nodes in this process get the samples directly too (:mod:`gyro_sim.ros.local`)."""
        created = time.monotonic()  # discovery starts with the node's participant (see _ready)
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
        self.published = 0
        #: the last sample published on /gyro/gimbal (dropped ones are not): what acknowledgements can reach
        self.last_measured = 0
        #: the samples dropped from /gyro/gimbal (ascending): what no acknowledger is short of
        self._dropped: List[int] = []
        #: why the run ended early, if it did
        self.error: Optional[str] = None
        self.finished = Future()

        publisher = publisher_factory(self, bus)
        self._pub_clock = publisher(ClockMsg, topics.CLOCK.name, profile(topics.CLOCK))
        self._pub_gimbal = publisher(JointState, topics.GIMBAL.name, profile(topics.GIMBAL))
        self._publisher = publisher
        #: /gyro/gimbal_truth, made when a sensor term is first on (a run without one has no such topic)
        self._pub_truth: Optional[Any] = None
        #: when that publisher was made, while it may not have matched its subscribers yet (monotonic s)
        self._truth_since: Optional[float] = None
        self._pub_axis = publisher(Vector3Stamped, topics.SPIN_AXIS.name, profile(topics.SPIN_AXIS))
        self._pub_config = publisher(String, topics.CONFIG.name, profile(topics.CONFIG))
        self._acks = AckTracker(self, dt_ns=self.dt_s * 1e9, timeout_s=float(self.values["ack_timeout_s"]))
        #: acknowledgers that fell short or were dropped, by name (set when the run is done; AckTracker.short)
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
        self._t0_wall: Optional[float] = None
        self._t0_sample = 0
        self._waiting_logged = False
        #: when discovery began: the discovery wait of the start gate (_ready) counts from here
        self._gate_t0 = created
        self._gate_open = False
        self._timer = self.create_timer(FAST_PERIOD_S, self._tick, clock=self._wall)
        self.get_logger().info(
            f"{self.values['model']} model, {self.samples_per_revolution} samples per revolution "
            f"(dt = {self.dt_s:.3f} s sim), "
            + (f"{self.values['revolutions']} revolutions" if self.limit else "until stopped")
            + (f", real_time_factor {self.values['real_time_factor']:g}" if self.values["real_time_factor"] else
               ", as fast as acknowledging subscribers keep up"))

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
            self._t0_wall = None  # re-anchor pacing at the current sample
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
            self._truth_since = time.monotonic()

    def _truth_matched(self) -> bool:
        """Whether a new /gyro/gimbal_truth publisher has matched every subscription the graph lists
        for it (a recorder pre-subscribes the topic), or waited TRUTH_MATCH_TIMEOUT_S.

        Until then no sample goes out: a recorder acknowledges nothing while a topic it records
        has a publisher but no message yet, so truth samples published before the match would be
        lost to it and, with the window full, leave it nothing to acknowledge.
        """
        if self._truth_since is None:
            return True
        listed = len(self.get_subscriptions_info_by_topic(topics.GIMBAL_TRUTH.name))
        if (self._pub_truth.get_subscription_count() >= listed
                or time.monotonic() - self._truth_since >= TRUTH_MATCH_TIMEOUT_S):
            self._truth_since = None
            return True
        return False

    # -- publishing -------------------------------------------------------
    def _allowed(self) -> int:
        """How many samples may go out now without outrunning an acknowledging subscriber.

        Acknowledgements name the last /gyro/gimbal sample handled, so they can reach no further
        than the last *measured* sample: one that has handled that has handled all it was sent
        (the recorder acknowledges the least over its topics), and the samples since, dropped from
        /gyro/gimbal, must not hold the run.  What may then be queued unacknowledged on /clock or
        /gyro/spin_axis is the run of drops plus the window, below the queue depth but for a run of
        more than ``DATA_DEPTH - ack_window`` drops (at drop_probability <= 0.5: 2**-100 or less).
        """
        window = int(self.values["ack_window"])
        published_ns = self._stamp_ns(self.published)
        slowest = self._acks.slowest_ns(published_ns)
        if slowest is None:
            return BATCH
        acked = self._acks.index(slowest)
        if acked >= self.last_measured:
            acked = self.published
        allowed = max(0, min(BATCH, acked + window - self.published))
        if allowed == 0:  # held back: name whom it waits for (once), drop a frozen one (ack_timeout_s)
            need = min(self.published - window + 1, self.last_measured)
            self._acks.hold(self._stamp_ns(need), published_ns)
        return allowed

    def _stamp_ns(self, i: int) -> int:
        return sample_stamp_ns(i, self.dt_s)

    def _tick(self) -> None:
        if self.finished.done():
            return
        if self.limit is not None and self.published >= self.limit:
            self._drain()
            return
        if self.published == 0 and not self._ready():
            return
        if not self._truth_matched():
            return
        n = self._allowed()
        rtf = float(self.values["real_time_factor"])
        if rtf > 0.0:
            now = time.monotonic()
            if self._t0_wall is None:
                self._t0_wall, self._t0_sample = now, self.published
            due = self._t0_sample + int((now - self._t0_wall) * rtf / self.dt_s) - self.published
            n = min(n, due)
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

    def _ready(self) -> bool:
        """Before the first sample: let discovery settle, so that no subscriber already up misses the start.

        Discovery takes hundreds of milliseconds: a monitor started before the simulator
        is not on its graph in its first milliseconds, and a run that starts at once can
        be over before anyone is matched.  So the first sample waits ``discovery_wait_s``
        from the node's creation
        (less once ``wait_for_ackers`` > 0 acknowledgers are found: an exact count needs
        no guess), then until every acknowledging subscriber found by then is matched on
        /gyro/gimbal and on each per-sample topic it subscribes to (they are waited for
        from the first sample on, :meth:`AckTracker.begin`).  Plain subscribers found by
        then must be matched too, for at most :data:`MATCH_GRACE_S` more: one whose QoS
        is incompatible never will be.
        """
        if self._gate_open:
            return True  # (a paced run may publish nothing at its first ticks)
        waited = time.monotonic() - self._gate_t0
        need = int(self.values["wait_for_ackers"])
        wait_s = float(self.values["discovery_wait_s"])
        ackers = self._acks.ackers()
        settled = waited >= wait_s or (need > 0 and len(ackers) >= need)
        plain = waited < wait_s + MATCH_GRACE_S
        per_sample = {pub.topic_name: pub for pub in (self._pub_clock, self._pub_gimbal, self._pub_truth,
                                                      self._pub_axis) if pub is not None}
        # every acknowledger found has said "ready" (its readers matched) and is among the readers
        if settled and len(ackers) >= need and self._acks.ready(per_sample, every_reader=plain):
            matched = self._matched(ackers, plain=plain)
            if matched is not None:
                self._acks.begin()
                self._gate_open = True
                self.get_logger().info(
                    f"first sample after {waited:.2f} s: {len(ackers)} acknowledging subscriber(s); matched "
                    + ", ".join(f"{topic} {n}" for topic, n in matched.items()))
                return True
        if not self._waiting_logged:
            self.get_logger().info(
                (f"waiting for {need} acknowledging subscriber(s) on /gyro/ack" if need else
                 f"waiting {wait_s:g} s for discovery") + " before the first sample")
            self._waiting_logged = True
        return False

    def _matched(self, ackers: frozenset, plain: bool) -> Optional[Dict[str, int]]:
        """The matched subscriptions per per-sample topic, or None while a discovered one is not
        matched yet: an acknowledger's (at least one per acknowledger on /gyro/gimbal, which
        every acknowledger reads), or, with ``plain``, anyone's; with ``plain`` also while a
        publisher on /gyro/ack has no node name yet (discovery tells endpoints before node
        names: seen here 1.2 s into a run under load, a monitor's ack publisher unnamed at 1.0 s)."""
        if self._pub_gimbal.get_subscription_count() < len(ackers):
            return None
        if plain and any(info.node_name == UNKNOWN_NODE for info in self.get_publishers_info_by_topic(ACK_TOPIC)):
            return None
        counts = {}
        for pub in (self._pub_clock, self._pub_gimbal, self._pub_truth, self._pub_axis):
            if pub is None:
                continue  # no truth topic: no sensor term on
            found = self.get_subscriptions_info_by_topic(pub.topic_name)
            want = len(found) if plain else sum(
                1 for info in found if f"{info.node_namespace.rstrip('/')}/{info.node_name}" in ackers)
            counts[pub.topic_name] = pub.get_subscription_count()
            if counts[pub.topic_name] < want:
                return None
        return counts

    def request_stop(self) -> None:
        """Publish no further sample; finish once the acknowledging subscribers have them all."""
        self.limit = self.published

    def _step_and_publish(self) -> None:
        stepper = self.stepper
        stepper.advance(self.dt_s)
        self.published += 1
        t_ns = self._stamp_ns(self.published)
        clock, gimbal, axis = self._msg_clock, self._msg_gimbal, self._msg_axis
        to_time(t_ns, clock.clock)
        to_time(t_ns, axis.header.stamp)
        velocities = list(stepper.velocities())
        v = axis.vector
        v.x, v.y, v.z = stepper.spin_axis()
        measured = stepper.measurement()
        self._pub_clock.publish(clock)
        if measured is not None:
            to_time(t_ns, gimbal.header.stamp)
            gimbal.position = list(measured)
            # the sensor adds no rate noise: the true rates, or none as from a rig's encoders
            gimbal.velocity = velocities if self.values["publish_velocity"] else []
            self._pub_gimbal.publish(gimbal)
            self.last_measured = self.published
        else:
            self._dropped.append(self.published)
        if self._pub_truth is not None:
            truth = self._msg_truth
            to_time(t_ns, truth.header.stamp)
            truth.position = list(stepper.positions())
            truth.velocity = velocities
            self._pub_truth.publish(truth)
        self._pub_axis.publish(axis)

    def _drain(self) -> None:
        """After the last sample: finish once every acknowledging subscriber has the last one
        measured (acknowledgements cannot name a sample dropped from /gyro/gimbal)."""
        published_ns = self._stamp_ns(self.published)
        slowest = self._acks.slowest_ns(published_ns)
        measured_ns = self._stamp_ns(self.last_measured)
        if slowest is not None and slowest < measured_ns:
            self._acks.hold(measured_ns, published_ns)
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
        one dropped that caught up from its queue).  A sample dropped by the sensor model never
        went out on /gyro/gimbal: nobody lacks it."""
        self.short = self._acks.short(self.published, measured=self._measured_upto)
        for name, gap in self.short.items():
            (self.get_logger().error if gap["short"] else self.get_logger().warning)(self._acks.describe(name, gap))

    def cut_short(self) -> None:
        """The grace period after a stop signal ended (or a second signal came) before every
        acknowledger had the last sample: name those short, as at the end of a run."""
        if self.finished.done():
            return
        self.get_logger().warning(f"stopped at sample {self.published} before every acknowledger had it")
        self._judge()

    def _measured_upto(self, i: int) -> int:
        """How many of samples 1..i went out on /gyro/gimbal (the sensor model drops some)."""
        return i - bisect.bisect_right(self._dropped, i)


def short_error(short: Dict[str, Dict[str, Any]]) -> Optional[str]:
    """The one-line error for a run after which acknowledgers were short (None if none was):
    what the simulator and gyro_stack print before exiting :data:`EXIT_SHORT`.  One that was
    dropped but caught up from its queue is in the report, not in the error."""
    short = {name: gap for name, gap in short.items() if gap["short"]}
    if not short:
        return None
    return "acknowledging subscribers short: " + ", ".join(
        f"{name} ({gap['short']} of {gap['expected']} samples)" for name, gap in short.items())


def main(argv: Optional[Sequence[str]] = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    own, ros = ros_args_split(argv)
    parser = ArgumentParser(
        prog="gyro_sim",
        description="Simulate a gyroscope on the rotating Earth and publish it on ROS 2 topics "
                    "(/clock, /gyro/gimbal, /gyro/spin_axis, /gyro/config).",
        epilog="Parameters: --ros-args --params-file config/NAME.yaml -p name:=value "
               "(see the README's parameter table).")
    parser.add_argument("--scenario", metavar="NAME", help="shorthand for --ros-args --params-file config/NAME.yaml")
    args = parser.parse_args(own)
    if args.scenario:
        from gyro_sim.resources import scenario_file

        try:
            path = scenario_file(args.scenario)
        except ParamsError as exc:
            fail(parser.prog, str(exc))
        # the scenario first, so that the user's own --ros-args override it
        ros = ["--ros-args", "--params-file", str(path), *ros[1:]]
    check_params_files(parser.prog, ros, SIM_NODE, SIM_PARAMS)
    with stop_signals(restore=False) as stop:
        rclpy.init(args=[parser.prog, *ros], signal_handler_options=SignalHandlerOptions.NO)
        node = None
        try:
            try:
                node = GyroSimNode()
            except (rclpy.exceptions.ParameterException, ParamsError) as exc:
                fail(parser.prog, str(exc))
            # SIGINT/SIGTERM: publish no more, let the acknowledging subscribers catch up, exit 0
            if not spin_until_done([node], node.finished.done, stop, on_stop=node.request_stop):
                node.cut_short()
        except ExternalShutdownException:
            pass
        finally:
            teardown([node])
    if node is not None and node.error:
        print(f"{parser.prog}: error: {node.error}", file=sys.stderr)
        raise SystemExit(1)
    error = short_error(node.short) if node is not None else None
    if error:
        print(f"{parser.prog}: error: {error}", file=sys.stderr)
        raise SystemExit(EXIT_SHORT)


if __name__ == "__main__":
    main()
