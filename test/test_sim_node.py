"""The simulator node, run for real in a subprocess and watched over DDS."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
import yaml
from support import Collector, get_parameters, scenario, service_result, set_parameters, wait_until

from gyro_sim.model.stepper import EsgStepper, sample_period_s, sample_stamp_ns
from gyro_sim.params import SIM_NODE, SIM_PARAMS
from gyro_sim.ros.flow import Acker
from gyro_sim.ros.qos import DATA_QOS, LATCHED_QOS
from gyro_sim.stamps import stamp_ns


def _sim_args(name: str, *extra: str):
    return ["--scenario", name, "--ros-args", *extra]


class Watcher:
    """The test's own acknowledging subscriber: sees every sample, like the monitor does."""

    def __init__(self, node):
        from geometry_msgs.msg import Vector3Stamped
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String

        self.acker = Acker(node)
        self.gimbal = []
        self.node = node
        node.create_subscription(JointState, "/gyro/gimbal", self._on_gimbal, DATA_QOS)
        self.axis = Collector(node, Vector3Stamped, "/gyro/spin_axis", DATA_QOS).messages
        self.clock = Collector(node, Clock, "/clock", DATA_QOS).messages
        self.config = Collector(node, String, "/gyro/config", LATCHED_QOS).messages

    def _on_gimbal(self, msg) -> None:
        self.gimbal.append(msg)
        self.acker.processed(stamp_ns(msg.header.stamp))


def test_every_sample_arrives_with_increasing_stamps_and_the_models_angles(rclpy_node, procs):
    watcher = Watcher(rclpy_node)
    revolutions = 3
    sim = procs.python("gyro_sim.ros.sim_node", *_sim_args("moscow_stable", "-p", f"revolutions:={revolutions}",
                                                        "-p", "wait_for_ackers:=1"))
    values = scenario("moscow_stable", revolutions=revolutions, wait_for_ackers=1)
    n = revolutions * values["samples_per_revolution"]
    # keep spinning: the simulator exits only once our acks say we have every sample
    wait_until(rclpy_node, lambda: sim.poll() is not None, 60, f"the simulator to publish {n} samples and exit")
    assert sim.returncode == 0
    wait_until(rclpy_node, lambda: len(watcher.axis) >= n and len(watcher.clock) >= n, 10, "spin axis and clock")
    assert len(watcher.gimbal) == n and len(watcher.axis) == n and len(watcher.clock) == n

    stamps = [stamp_ns(m.header.stamp) for m in watcher.gimbal]
    assert stamps == [sample_stamp_ns(i, sample_period_s(values)) for i in range(1, n + 1)]
    assert all(b > a > 0 for a, b in zip(stamps, stamps[1:]))  # i * dt: never zero, strictly increasing
    assert [stamp_ns(m.clock) for m in watcher.clock] == stamps
    assert [stamp_ns(m.header.stamp) for m in watcher.axis] == stamps

    stepper = EsgStepper(values)  # the model, integrated here
    for msg, axis in zip(watcher.gimbal, watcher.axis):
        stepper.advance(sample_period_s(values))
        assert list(msg.name) == ["alpha1", "alpha2"]
        assert max(abs(a - b) for a, b in zip(msg.position, stepper.positions())) <= 1e-9
        assert max(abs(a - b) for a, b in zip(msg.velocity, stepper.velocities())) <= 1e-9 * 7.3e-5
        k = (axis.vector.x, axis.vector.y, axis.vector.z)
        assert max(abs(a - b) for a, b in zip(k, stepper.spin_axis())) <= 1e-9
        assert axis.header.frame_id == "earth"

    config = yaml.safe_load(watcher.config[-1].data)[SIM_NODE]["ros__parameters"]
    assert config == values  # the bag-describing configuration is the full, resolved set
    assert "done: 1080 samples (3 revolutions)" in procs.log(sim)


def test_a_late_configuration_subscriber_still_gets_it(rclpy_node, procs):
    from std_msgs.msg import String

    sim = procs.python("gyro_sim.ros.sim_node", *_sim_args("equatorial_fig2_4", "-p", "real_time_factor:=1.0"))
    # "late": subscribed only once the configuration is out (a first subscriber has it)
    first = Collector(rclpy_node, String, "/gyro/config", LATCHED_QOS)
    wait_until(rclpy_node, lambda: first.messages, 20, "the simulator's /gyro/config")
    late = Collector(rclpy_node, String, "/gyro/config", LATCHED_QOS)
    wait_until(rclpy_node, lambda: late.messages, 10, "/gyro/config")
    config = yaml.safe_load(late.messages[0].data)[SIM_NODE]["ros__parameters"]
    assert config["base"] == "equatorial" and config["mc1"] == -0.1
    assert sim.poll() is None


@pytest.mark.parametrize("listed", [[], ["m21", "mc1"]], ids=["empty", "two"])
def test_unknown_torques_from_a_params_file_reach_the_configuration(rclpy_node, procs, tmp_path, listed):
    """A string array with an empty default (gyro_sim.ros.parameters: declared with dynamic typing):
    rcl reads [] as not set, and a non-empty list must not meet a byte-array declaration."""
    from std_msgs.msg import String

    path = tmp_path / "rig.yaml"
    path.write_text(f"gyro_sim:\n  ros__parameters:\n    unknown_torques: [{', '.join(listed)}]\n")
    sim = procs.python("gyro_sim.ros.sim_node", *_sim_args("moscow_stable", "--params-file", str(path),
                                                           "-p", "real_time_factor:=1.0"))
    configs = Collector(rclpy_node, String, "/gyro/config", LATCHED_QOS)
    wait_until(rclpy_node, lambda: configs.messages, 20, "the simulator's /gyro/config")
    config = yaml.safe_load(configs.messages[0].data)[SIM_NODE]["ros__parameters"]
    assert config["unknown_torques"] == listed
    assert sim.poll() is None


# (values, what the reason must say): rclpy's own range and type checks answer
# first where the descriptor covers the case, ours for the rest.
REFUSALS = [
    (dict(m21=float("nan")), ("m21", "nan")),
    (dict(m22=float("inf")), ("m22", "inf")),
    (dict(mc1=5e3), ("mc1", "5000")),
    (dict(m21="strong"), ("m21 must be a number", "strong")),
    (dict(real_time_factor=True), ("real_time_factor must be a number", "True")),
    (dict(latitude_deg=10.0), ("latitude_deg", "read-only")),
    (dict(base="tilted"), ("base", "read-only")),
    (dict(model="fluxgate"), ("model", "read-only")),
    (dict(real_time_factor=-1.0), ("real_time_factor", "-1")),
    (dict(samples_per_revolution=10), ("samples_per_revolution", "read-only")),
]


def test_parameter_refusals_through_the_parameter_service(rclpy_node, procs):
    from rclpy.parameter_client import AsyncParameterClient
    from sensor_msgs.msg import JointState

    sim = procs.python("gyro_sim.ros.sim_node", *_sim_args("moscow_stable", "-p", "real_time_factor:=2e5"))
    client = AsyncParameterClient(rclpy_node, SIM_NODE)
    assert client.wait_for_services(20.0)
    gimbal = Collector(rclpy_node, JointState, "/gyro/gimbal", DATA_QOS)
    before = get_parameters(rclpy_node, client, "m21", "m22", "mc1", "latitude_deg", "base", "real_time_factor")
    for params, reason in REFUSALS:
        (result,) = set_parameters(rclpy_node, client, **params)
        assert not result.successful, params
        assert all(word in result.reason for word in reason), (params, result.reason)
    assert get_parameters(rclpy_node, client, "m21", "m22", "mc1", "latitude_deg", "base", "real_time_factor") == before
    # and every refused parameter keeps its declared type (a dynamically typed descriptor took
    # the refused value's: `ros2 param describe /gyro_sim m21` said string after m21 := 'strong')
    from gyro_sim.ros.parameters import declared_type

    names = sorted({name for params, _ in REFUSALS for name in params})
    described = {d.name: d for d in service_result(rclpy_node, lambda: client.describe_parameters(names),
                                                   "describe_parameters").descriptors}
    specs = {s.name: s for s in SIM_PARAMS}
    assert {n: described[n].type for n in names} == {n: declared_type(specs[n]).value for n in names}
    assert not any(described[n].dynamic_typing for n in names)

    # still publishing after every refusal
    seen = len(gimbal.messages)
    wait_until(rclpy_node, lambda: len(gimbal.messages) > seen + 5, 10, "samples after the refusals")

    # a valid change is applied, and announced on /gyro/config
    (result,) = set_parameters(rclpy_node, client, m21=0.05)
    assert result.successful, result.reason
    assert get_parameters(rclpy_node, client, "m21") == [0.05]
    assert sim.poll() is None


@pytest.mark.parametrize("args,message", [
    (["--scenario", "nowhere"], "unknown scenario 'nowhere'"),
    (["--frobnicate"], "unrecognized arguments: --frobnicate"),
    (["--ros-args", "-p", "m21:=strong"], "m21 must be a number, got str 'strong'"),
    (["--ros-args", "-p", "latitude_deg:=95.0"], "latitude_deg"),
    (["--ros-args", "-p", "base:=tilted"], "base must be one of polar, equatorial, custom"),
    (["--ros-args", "-p", "unknown_torques:=[m21, m99]"], "unknown_torques: 'm99' is not one of m11, m12, m21"),
])
def test_bad_start_up_input_is_one_line_and_exit_2(ros_env, args, message):
    proc = subprocess.run([sys.executable, "-m", "gyro_sim.ros.sim_node", *args], env=ros_env, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and lines[0].startswith("gyro_sim: error:"), proc.stderr


@pytest.mark.parametrize("content,message", [
    ("gyro_sim:\n  ros__parameters:\n    m21: [oops\n", "not valid YAML (line 4"),
    ("gyro_sim:\n\tros__parameters: {}\n", "not valid YAML (line 2"),
    ("gyro_sim:\n  ros__parameters:\n    m99: 0.1\n", "unknown parameter 'm99'"),
    ("gyro_sim:\n  ros__parameters:\n    m21: fast\n", "m21 must be a number"),
    ("gyro_sim:\n  ros__parameters:\n    m21:\n", "m21 has no value"),
    ("gyro_sim:\n  params:\n    m21: 0.1\n", "no 'ros__parameters' mapping"),
    ("gyro_sim:\n  ros__parameters:\n    unknown_torques: [m21, m21]\n", "unknown_torques names m21 more than once"),
])
def test_bad_params_file_is_one_line_and_exit_2(ros_env, tmp_path, content, message):
    path = tmp_path / "bad.yaml"
    path.write_text(content)
    proc = subprocess.run([sys.executable, "-m", "gyro_sim.ros.sim_node", "--ros-args", "--params-file", str(path)],
                          env=ros_env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and str(path) in lines[0], proc.stderr


def test_real_time_factor_paces_against_the_wall_clock(rclpy_node, procs):
    """At real_time_factor R a run of N samples takes at least N dt / R wall seconds."""
    values = scenario("moscow_stable")
    dt = sample_period_s(values)
    rtf = dt / 0.01  # 100 samples per wall second
    watcher = Watcher(rclpy_node)
    sim = procs.python("gyro_sim.ros.sim_node", *_sim_args("moscow_stable", "-p", f"real_time_factor:={rtf}",
                                                        "-p", "revolutions:=1", "-p", "wait_for_ackers:=1"))
    wait_until(rclpy_node, lambda: watcher.gimbal, 30, "the first sample")
    t0 = time.monotonic()
    wait_until(rclpy_node, lambda: len(watcher.gimbal) >= 360, 60, "one revolution")
    elapsed = time.monotonic() - t0
    wait_until(rclpy_node, lambda: sim.poll() is not None, 20, "the simulator to exit")
    assert sim.returncode == 0
    assert elapsed >= 359 * 0.01 * 0.95  # never faster than the factor allows
    assert len(watcher.gimbal) == 360


def test_every_parameter_has_a_descriptor_matching_the_table(rclpy_node, procs):
    from rcl_interfaces.srv import DescribeParameters

    procs.python("gyro_sim.ros.sim_node", *_sim_args("moscow_stable", "-p", "real_time_factor:=1.0"))
    client = rclpy_node.create_client(DescribeParameters, f"/{SIM_NODE}/describe_parameters")
    assert client.wait_for_service(20.0)
    answer = service_result(rclpy_node, lambda: client.call_async(
        DescribeParameters.Request(names=[s.name for s in SIM_PARAMS])), "describe_parameters")
    described = {d.name: d for d in answer.descriptors}
    for spec in SIM_PARAMS:
        d = described[spec.name]
        assert d.description == spec.description
        assert d.read_only == spec.read_only
        if spec.kind == "double" and spec.min is not None:
            assert d.floating_point_range[0].from_value == spec.min
            assert d.floating_point_range[0].to_value == spec.max
        if spec.kind == "integer" and spec.min is not None:
            assert (d.integer_range[0].from_value, d.integer_range[0].to_value) == (spec.min, spec.max)


def test_a_torque_change_takes_effect_at_the_next_step(rclpy_node, procs):
    """Set m21 mid-run: the samples equal the model integrated with m21 switched after the
    sample the simulator names in its log."""
    import re

    from rclpy.parameter_client import AsyncParameterClient

    values = scenario("moscow_stable", revolutions=2, wait_for_ackers=1)
    rtf = sample_period_s(values) / 0.004  # 250 samples per wall second
    watcher = Watcher(rclpy_node)
    sim = procs.python("gyro_sim.ros.sim_node", *_sim_args("moscow_stable", "-p", "revolutions:=2",
                                                        "-p", "wait_for_ackers:=1", "-p", f"real_time_factor:={rtf}"))
    client = AsyncParameterClient(rclpy_node, SIM_NODE)
    assert client.wait_for_services(20.0)
    wait_until(rclpy_node, lambda: len(watcher.gimbal) >= 100, 30, "100 samples")
    (result,) = set_parameters(rclpy_node, client, m21=0.05)
    assert result.successful, result.reason
    wait_until(rclpy_node, lambda: sim.poll() is not None, 60, "the simulator to finish")
    assert sim.returncode == 0
    changed_at = int(re.search(r"parameters changed at sample (\d+): m21=0.05", procs.log(sim)).group(1))
    assert 100 <= changed_at < 700
    stepper = EsgStepper(values)
    worst = 0.0
    for i, msg in enumerate(watcher.gimbal, start=1):
        if i == changed_at + 1:
            stepper.set_values({"m21": 0.05})
        stepper.advance(sample_period_s(values))
        worst = max(worst, *(abs(a - b) for a, b in zip(msg.position, stepper.positions())))
    assert len(watcher.gimbal) == 720 and worst <= 1e-9
    # and the change is in the configuration that a bag would record
    assert yaml.safe_load(watcher.config[-1].data)[SIM_NODE]["ros__parameters"]["m21"] == 0.05


def test_integers_given_for_doubles_are_stored_as_doubles(rclpy_node, procs):
    """`-p latitude_deg:=55` or `ros2 param set /gyro_sim m22 1`: tools then see the declared type."""
    from rcl_interfaces.msg import ParameterType
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter_client import AsyncParameterClient

    procs.python("gyro_sim.ros.sim_node", "--ros-args", "-p", "latitude_deg:=55", "-p", "real_time_factor:=1",
                 name="sim")
    client = AsyncParameterClient(rclpy_node, SIM_NODE)
    assert client.wait_for_services(20.0)
    (result,) = set_parameters(rclpy_node, client, m22=1)
    assert result.successful, result.reason
    raw = rclpy_node.create_client(GetParameters, f"/{SIM_NODE}/get_parameters")
    values = service_result(rclpy_node, lambda: raw.call_async(GetParameters.Request(
        names=["latitude_deg", "real_time_factor", "m22"])), "get_parameters").values
    assert [v.type for v in values] == [ParameterType.PARAMETER_DOUBLE] * 3
    assert [v.double_value for v in values] == [55.0, 1.0, 1.0]
