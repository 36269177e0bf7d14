"""The simulator node ``gyro_sim``: integrates a model and publishes it on sim time.

A thin adapter: parameters come from :data:`gyro_sim.params.SIM_PARAMS`,
the physics from :mod:`gyro_sim.model`, and pacing from
:mod:`gyro_sim.flow`.  It is the only ``/clock`` publisher; sample ``i``
is stamped ``i * dt`` (never zero), with ``dt`` = one revolution (2 pi of
tau, a sidereal day) / ``samples_per_revolution``.
"""

from __future__ import annotations

import sys
import time
from typing import Any, Dict, List, Optional, Sequence

import rclpy
import yaml
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.signals import SignalHandlerOptions
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future
from geometry_msgs.msg import Vector3Stamped
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from .cli import ArgumentParser, check_params_files, fail, ros_args_split, stop_signals
from .errors import GyroSimError, ParamsError
from .flow import DATA_QOS, LATCHED_QOS, AckTracker, to_time
from .local import LocalBus, publisher_factory
from .model.stepper import RUNTIME_PARAMS, Stepper, make_stepper, sample_period_s, sample_stamp_ns
from .params import SIM_NODE, SIM_PARAMS, ParamSpec
from .spinning import spin_until_done, teardown

__all__ = ["GyroSimNode", "main", "descriptor", "config_yaml", "TOPIC_CLOCK", "TOPIC_GIMBAL", "TOPIC_SPIN_AXIS",
           "TOPIC_CONFIG"]

TOPIC_CLOCK = "/clock"
TOPIC_GIMBAL = "/gyro/gimbal"
TOPIC_SPIN_AXIS = "/gyro/spin_axis"
TOPIC_CONFIG = "/gyro/config"

#: Samples published per timer callback at most, so that acknowledgements
#: (and, in one process, the subscribers) get the executor between batches.
BATCH = 50
#: Timer period when running as fast as allowed, s.
FAST_PERIOD_S = 0.001
#: How long the last samples may take to reach every matched reader at exit, s.
DRAIN_TIMEOUT_S = 2.0


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """A ROS parameter descriptor (description, ranges, read-only) for one spec."""
    # Types are checked by the spec (dynamic_typing), so that a refusal names the
    # parameter and the value, and an integer is accepted where a double is due.
    d = ParameterDescriptor(description=spec.description, read_only=spec.read_only, dynamic_typing=True)
    when = ("read-only: set it at start-up (-p NAME:=VALUE or a params file)" if spec.read_only
            else "may change at runtime: takes effect at the next integration step")
    if spec.choices:
        d.additional_constraints = "one of: " + ", ".join(spec.choices) + "; " + when
    elif spec.kind == "double[]" and spec.range_text():
        d.additional_constraints = f"{spec.length} values in {spec.range_text()}; {when}"
    else:
        d.additional_constraints = when
    if spec.kind == "double" and spec.min is not None and spec.max is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.min), to_value=float(spec.max), step=0.0)]
    elif spec.kind == "integer" and spec.min is not None and spec.max is not None:
        d.integer_range = [IntegerRange(from_value=int(spec.min), to_value=int(spec.max), step=1)]
    return d


def config_yaml(values: Dict[str, Any]) -> str:
    """The full parameter set as a ROS params file: a bag's /gyro/config replays as one."""
    return yaml.safe_dump({SIM_NODE: {"ros__parameters": values}}, sort_keys=False)


class GyroSimNode(Node):
    """Integrates the configured model and publishes /clock, /gyro/gimbal, /gyro/spin_axis, /gyro/config."""

    def __init__(self, bus: Optional[LocalBus] = None, **kwargs: Any):
        """``bus``: nodes in this process get the samples directly too (:mod:`gyro_sim.local`)."""
        super().__init__(SIM_NODE, **kwargs)
        self._specs = {s.name: s for s in SIM_PARAMS}
        self._starting = True
        self.add_pre_set_parameters_callback(self._as_declared_type)
        self.add_on_set_parameters_callback(self._validate)
        # Start-up values (-p, params files) do not pass the pre-set callback;
        # rclpy keeps them in this dict until they are declared.
        overrides = getattr(self, "_parameter_overrides", None)
        if isinstance(overrides, dict):
            for p in self._as_declared_type(list(overrides.values())):
                overrides[p.name] = p
        self.add_post_set_parameters_callback(self._apply)
        for spec in SIM_PARAMS:
            self.declare_parameter(spec.name, spec.default, descriptor(spec))
        self.values: Dict[str, Any] = {s.name: self.get_parameter(s.name).value for s in SIM_PARAMS}
        for name, spec in self._specs.items():
            self.values[name] = spec.coerce(self.values[name])
        try:
            self.stepper: Stepper = make_stepper(self.values)
        except (ValueError, GyroSimError) as exc:
            raise ParamsError(str(exc)) from None
        self._starting = False

        self.dt_s = sample_period_s(self.values)
        self.samples_per_revolution = int(self.values["samples_per_revolution"])
        #: the sample after which the run ends (None: until stopped)
        self.limit: Optional[int] = int(self.values["revolutions"]) * self.samples_per_revolution or None
        self.published = 0
        #: why the run ended early, if it did
        self.error: Optional[str] = None
        self.finished = Future()

        publisher = publisher_factory(self, bus)
        self._pub_clock = publisher(ClockMsg, TOPIC_CLOCK, DATA_QOS)
        self._pub_gimbal = publisher(JointState, TOPIC_GIMBAL, DATA_QOS)
        self._pub_axis = publisher(Vector3Stamped, TOPIC_SPIN_AXIS, DATA_QOS)
        self._pub_config = publisher(String, TOPIC_CONFIG, LATCHED_QOS)
        self._acks = AckTracker(self)

        self._msg_clock = ClockMsg()
        self._msg_gimbal = JointState()
        self._msg_gimbal.header.frame_id = "gimbal_base"
        self._msg_gimbal.name = list(self.stepper.joint_names)
        self._msg_axis = Vector3Stamped()
        self._msg_axis.header.frame_id = self.stepper.frame_id

        self._publish_config()
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._t0_wall: Optional[float] = None
        self._t0_sample = 0
        self._waiting_logged = False
        self._timer = self.create_timer(FAST_PERIOD_S, self._tick, clock=self._wall)
        self.get_logger().info(
            f"{self.values['model']} model, {self.samples_per_revolution} samples per revolution "
            f"(dt = {self.dt_s:.3f} s sim), "
            + (f"{self.values['revolutions']} revolutions" if self.limit else "until stopped")
            + (f", real_time_factor {self.values['real_time_factor']:g}" if self.values["real_time_factor"] else
               ", as fast as acknowledging subscribers keep up"))

    # -- parameters -------------------------------------------------------
    def _as_declared_type(self, params: List[Parameter]) -> List[Parameter]:
        """An integer given for a double parameter (``m21:=1``) is stored as a double,
        so that tools see the type the table declares."""
        out = []
        for p in params:
            spec = self._specs.get(p.name)
            if spec is not None and spec.kind == "double" and p.type_ == Parameter.Type.INTEGER:
                p = Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
            out.append(p)
        return out

    def _validate(self, params: List[Parameter]) -> SetParametersResult:
        result = SetParametersResult(successful=True)
        for p in params:
            spec = self._specs.get(p.name)
            if spec is None:
                # use_sim_time and rclpy's own parameters are not ours to police
                continue
            if not self._starting and spec.read_only:
                result.successful, result.reason = False, f"{p.name} is read-only while the simulator runs"
                return result
            reason = spec.check(p.value)
            if reason:
                result.successful, result.reason = False, reason
                return result
        if not self._starting:
            trial = dict(self.values)
            trial.update({p.name: self._specs[p.name].coerce(p.value) for p in params if p.name in self._specs})
            try:
                make_stepper(trial)  # cross-parameter consistency, e.g. a physical gyrocompass
            except (ValueError, GyroSimError) as exc:
                result.successful, result.reason = False, str(exc)
        return result

    def _apply(self, params: List[Parameter]) -> None:
        if self._starting:
            return
        changed = {p.name: self._specs[p.name].coerce(p.value) for p in params if p.name in RUNTIME_PARAMS}
        if not changed:
            return
        self.values.update(changed)
        self.stepper.set_values(changed)
        if "real_time_factor" in changed:
            self._t0_wall = None  # re-anchor pacing at the current sample
        self._publish_config()
        self.get_logger().info("parameters changed at sample %d: %s" % (
            self.published, ", ".join(f"{k}={v}" for k, v in changed.items())))

    def _publish_config(self) -> None:
        self._pub_config.publish(String(data=config_yaml(self.values)))

    # -- publishing -------------------------------------------------------
    def _allowed(self) -> int:
        """How many samples may go out now without outrunning an acknowledging subscriber."""
        window = int(self.values["ack_window"])
        slowest = self._acks.slowest_ns(self._stamp_ns(self.published))
        if slowest is None:
            return BATCH
        acked = int(round(slowest / (self.dt_s * 1e9)))
        return max(0, min(BATCH, acked + window - self.published))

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
                    break  # a subscriber in this process stopped the run (gyro_sim.local)
                self._step_and_publish()
        except GyroSimError as exc:  # the model cannot go on (e.g. a gyrocompass axis at the vertical)
            self.error = f"stopped at sample {self.published}: {exc}"
            self.get_logger().error(self.error)
            self.request_stop()

    def _ready(self) -> bool:
        """Before the first sample: the awaited acknowledgers are on the graph and
        matched to /gyro/gimbal, so that none of them misses the start."""
        need = int(self.values["wait_for_ackers"])
        ackers = len(self._acks.ackers())
        if ackers >= need and self._pub_gimbal.get_subscription_count() >= ackers:
            self._acks.begin()
            return True
        if not self._waiting_logged:
            self.get_logger().info(f"waiting for {need} acknowledging subscriber(s) on /gyro/ack")
            self._waiting_logged = True
        return False

    def request_stop(self) -> None:
        """Publish no further sample; finish once the acknowledging subscribers have them all."""
        self.limit = self.published

    def _step_and_publish(self) -> None:
        self.stepper.advance(self.dt_s)
        self.published += 1
        t_ns = self._stamp_ns(self.published)
        clock, gimbal, axis = self._msg_clock, self._msg_gimbal, self._msg_axis
        to_time(t_ns, clock.clock)
        to_time(t_ns, gimbal.header.stamp)
        to_time(t_ns, axis.header.stamp)
        gimbal.position = list(self.stepper.positions())
        gimbal.velocity = list(self.stepper.velocities())
        v = axis.vector
        v.x, v.y, v.z = self.stepper.spin_axis()
        self._pub_clock.publish(clock)
        self._pub_gimbal.publish(gimbal)
        self._pub_axis.publish(axis)

    def _drain(self) -> None:
        """After the last sample: finish once every acknowledging subscriber has it."""
        slowest = self._acks.slowest_ns(self._stamp_ns(self.published))
        if slowest is None or slowest >= self._stamp_ns(self.published):
            # What the acks do not cover (the other topics' last samples, and
            # non-acknowledging subscribers) must at least reach the readers'
            # caches before this process and its writers go away.
            deadline = time.monotonic() + DRAIN_TIMEOUT_S
            for pub in (self._pub_clock, self._pub_gimbal, self._pub_axis, self._pub_config):
                pub.wait_for_all_acked(Duration(seconds=max(0.0, deadline - time.monotonic())))
            self.get_logger().info(
                f"done: {self.published} samples ({self.published / self.samples_per_revolution:g} revolutions)")
            self.finished.set_result(self.published)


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
        from .resources import scenario_file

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
            spin_until_done([node], node.finished.done, stop, on_stop=node.request_stop)
        except ExternalShutdownException:
            pass
        finally:
            teardown([node])
    if node is not None and node.error:
        print(f"{parser.prog}: error: {node.error}", file=sys.stderr)
        raise SystemExit(1)


if __name__ == "__main__":
    main()
