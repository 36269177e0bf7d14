"""The sensor model in the running simulator: /gyro/gimbal measures, /gyro/gimbal_truth is the truth.

Real nodes: ``gyro_stack`` (one process, the in-process hand-over) and the simulator, monitor and
recorder as separate processes over DDS, with dropped samples and a small ``ack_window`` so that
flow control that waited for a dropped sample would stall.  The bags are compared bit for bit
with each other, with a noise-free run and with the pure model (gyro_sim/model/sensor.py).
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any, Dict, List, Tuple

import numpy as np
import pytest
import yaml
from support import REPO, scenario

from gyro_sim.model.sensor import SensedStepper
from gyro_sim.model.stepper import make_stepper, sample_period_s, sample_stamp_ns
from gyro_sim.params import SIM_NODE
from gyro_sim.recording import BagReader

pytestmark = pytest.mark.ros  # every test runs gyro_stack or nodes as processes

STACK = "gyro_sim.app.stack"
SIM = "gyro_sim.ros.sim_node"
RECORD = "gyro_sim.ros.record_node"
MONITOR = "gyro_sim.app.monitor"

REVOLUTIONS = 3
TYPES = {"/clock": "rosgraph_msgs/msg/Clock", "/gyro/gimbal": "sensor_msgs/msg/JointState",
         "/gyro/gimbal_truth": "sensor_msgs/msg/JointState", "/gyro/spin_axis": "geometry_msgs/msg/Vector3Stamped"}
SAMPLE_TOPICS = tuple(TYPES)
#: every measurement term on, dropouts frequent enough that runs of them exceed the small ack window
SENSOR = {"noise_sigma_rad": [1e-3, 5e-4], "bias_rad": [2e-4, -1e-4], "quantization_rad": 1e-5,
          "drop_probability": 0.2, "noise_seed": 17, "publish_velocity": False}
Z = 4.5

Messages = Dict[str, List[Tuple[int, bytes]]]


def _yaml(value: Any) -> str:
    """A value as YAML that PyYAML (--set) and rcl (-p) both read back as its type (1e-05 needs a dot)."""
    if isinstance(value, list):
        return "[" + ", ".join(_yaml(v) for v in value) + "]"
    if isinstance(value, float):
        text = repr(value)
        return text.replace("e", ".0e") if "e" in text and "." not in text else text
    return json.dumps(value)


def _stack(ros_env, bag: Path, settings: Dict[str, Any]) -> Dict[str, Any]:
    sets = [f"--set={k}={_yaml(v)}" for k, v in settings.items()]
    proc = subprocess.run([sys.executable, "-m", STACK, "--quiet", "--scenario", "moscow_stable", "--revolutions",
                           str(REVOLUTIONS), "-o", str(bag), "--no-plot", "--json", *sets], env=ros_env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout)


def _read(bag: Path) -> Messages:
    out: Messages = {}
    with BagReader(bag) as reader:
        for m in reader.messages():
            out.setdefault(m.topic, []).append((m.publish_time_ns, bytes(m.data)))
    return out


def _decoded(messages: Messages, topic: str) -> list:
    """A topic's messages decoded: compared field by field (the CDR's alignment padding is whatever
    the serializer's buffer held, so equal messages need not be equal bytes)."""
    from rclpy.serialization import deserialize_message

    from gyro_sim.ros.messages import message_class

    cls = message_class(TYPES[topic])
    return [deserialize_message(data, cls) for _t, data in messages[topic]]


def _joint_states(messages: Messages, topic: str):
    return _decoded(messages, topic)


def _config(messages: Messages) -> Dict[str, Any]:
    """The simulator's parameters from the last /gyro/config of a bag."""
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import String

    return yaml.safe_load(deserialize_message(messages["/gyro/config"][-1][1], String).data)[SIM_NODE][
        "ros__parameters"]


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _values(**settings: Any) -> Dict[str, Any]:
    return scenario("moscow_stable", **dict(settings, revolutions=REVOLUTIONS))


@pytest.fixture(scope="module")
def runs(tmp_path_factory, ros_env_module):
    """A noise-free gyro_stack run, one with every measurement term on, one with the random drift torque."""
    tmp = tmp_path_factory.mktemp("sensor_runs")
    results = {}
    for name, settings in (("clean", {}), ("sensor", SENSOR), ("drift", {"drift_noise_density": 1e-8,
                                                                         "noise_seed": 3})):
        result = _stack(ros_env_module, tmp / name, settings)
        results[name] = (result, _read(tmp / name))
    return results


@pytest.fixture(scope="module")
def ros_env_module():
    import os

    return dict(os.environ)


def test_a_noise_free_run_publishes_no_truth_and_is_todays_run(runs):
    result, messages = runs["clean"]
    n = REVOLUTIONS * 360
    assert "/gyro/gimbal_truth" not in messages
    assert len(messages["/gyro/gimbal"]) == result["samples_published"] == n
    # the example bag (scripts/make_bags.sh: the same scenario by gyro_stack, before the sensor existed,
    # and before the error-controlled integrator): the same stamps, names and frames, and the same
    # angles to the integrators' accuracy (each keeps mu within 1e-10 over these revolutions)
    example = _read(REPO / "bags" / "moscow_stable")
    old, new = _decoded(example, "/clock")[:n], _decoded(messages, "/clock")
    assert [m.clock for m in old] == [m.clock for m in new]
    old, new = _decoded(example, "/gyro/gimbal")[:n], _decoded(messages, "/gyro/gimbal")
    assert [(m.header, list(m.name)) for m in old] == [(m.header, list(m.name)) for m in new]
    worst = max(abs(a - b) for o, w in zip(old, new) for a, b in zip(list(o.position) + list(o.velocity),
                                                                    list(w.position) + list(w.velocity)))
    assert worst < 1e-9, worst
    old, new = _decoded(example, "/gyro/spin_axis")[:n], _decoded(messages, "/gyro/spin_axis")
    assert [m.header for m in old] == [m.header for m in new]
    assert max(abs(a - b) for o, w in zip(old, new) for a, b in zip((o.vector.x, o.vector.y, o.vector.z),
                                                                    (w.vector.x, w.vector.y, w.vector.z))) < 1e-9
    assert _config(messages)["noise_sigma_rad"] == [0.0, 0.0]


def test_the_truth_of_a_sensor_run_is_the_noise_free_run_bit_for_bit(runs):
    _clean_result, clean = runs["clean"]
    _result, sensor = runs["sensor"]
    assert _decoded(sensor, "/gyro/gimbal_truth") == _decoded(clean, "/gyro/gimbal")
    for topic in ("/clock", "/gyro/spin_axis"):
        assert _decoded(sensor, topic) == _decoded(clean, topic), topic  # dropped samples still advance /clock


def test_the_measurement_has_the_configured_statistics_and_no_velocities(runs):
    result, messages = runs["sensor"]
    truth = {_stamp(m): m for m in _joint_states(messages, "/gyro/gimbal_truth")}
    measured = _joint_states(messages, "/gyro/gimbal")
    n, kept = len(truth), len(measured)
    assert n == REVOLUTIONS * 360 == result["samples_published"]
    p = SENSOR["drop_probability"]
    assert abs(kept / n - (1 - p)) <= Z * math.sqrt(p * (1 - p) / n), f"seed {SENSOR['noise_seed']}: {kept} of {n}"
    assert result["samples_monitored"] == kept  # the monitor got every measurement
    err = []
    for m in measured:
        t = truth[_stamp(m)]  # the same stamp as its truth
        assert list(m.velocity) == [] and len(t.velocity) == 2  # velocity-free mode; the truth keeps them
        assert list(m.name) == list(t.name) == ["alpha1", "alpha2"]
        err.append([a - b for a, b in zip(m.position, t.position)])
    err = np.array(err)
    sigma, bias, q = np.array(SENSOR["noise_sigma_rad"]), np.array(SENSOR["bias_rad"]), SENSOR["quantization_rad"]
    sd = np.sqrt(sigma ** 2 + q ** 2 / 12.0)
    mean, spread = err.mean(axis=0), err.std(axis=0, ddof=1)
    assert np.all(np.abs(mean - bias) <= Z * sd / math.sqrt(kept)), f"seed {SENSOR['noise_seed']}: mean {mean}"
    assert np.all(np.abs(spread - sd) <= Z * sd / math.sqrt(2 * (kept - 1))), f"seed {SENSOR['noise_seed']}: {spread}"
    print(f"measurement - truth over {kept} samples: mean {mean}, sd {spread} rad (bias {bias}, sd {sd})")


def test_the_bag_is_the_pure_sensor_model_and_carries_its_parameters(runs):
    _result, messages = runs["sensor"]
    values = _values(**SENSOR)
    config = _config(messages)
    for name, value in SENSOR.items():
        assert config[name] == value, name
    sensed = SensedStepper(make_stepper(values), values)
    dt = sample_period_s(values)
    expected = []
    for i in range(1, REVOLUTIONS * 360 + 1):
        sensed.advance(dt)
        if sensed.measurement() is not None:
            expected.append((sample_stamp_ns(i, dt), sensed.measurement()))
    got = [(_stamp(m), tuple(m.position)) for m in _joint_states(messages, "/gyro/gimbal")]
    assert got == expected  # stamps and angles, bit for bit


def test_the_random_drift_torque_moves_the_truth_and_not_the_nominal_torques(runs):
    _result, clean = runs["clean"]
    result, drift = runs["drift"]
    truth = _joint_states(drift, "/gyro/gimbal_truth")
    measured = _joint_states(drift, "/gyro/gimbal")
    assert [m.position for m in measured] == [t.position for t in truth]  # no measurement term on
    clean_pos = np.array([m.position for m in _joint_states(clean, "/gyro/gimbal")])
    dev = np.array([t.position for t in truth]) - clean_pos
    assert np.max(np.abs(dev)) > 1e-6  # the motion itself changed
    values = _values(drift_noise_density=1e-8, noise_seed=3)
    sensed = SensedStepper(make_stepper(values), values)
    for msg in truth:
        sensed.advance(sample_period_s(values))
        assert tuple(msg.position) == sensed.positions()
    assert result["parameters"]["m21"] == 0.1 and result["parameters"]["drift_noise_density"] == 1e-8


def test_separate_processes_with_dropouts_and_a_small_window_give_the_same_bag(runs, procs, tmp_path):
    """Simulator, monitor and recorder over DDS, ack_window 3, drop_probability 0.2: the run ends (flow
    control waits for the last published measurement, not for a dropped sample) and its bag holds
    the same data as gyro_stack's, message for message."""
    _result, stack = runs["sensor"]
    bag = tmp_path / "separate"
    recorder = procs.python(RECORD, "-o", str(bag), name="record")
    monitor = procs.python(MONITOR, name="monitor")
    params = [f"{k}:={_yaml(v)}" for k, v in SENSOR.items()]
    args = ["--scenario", "moscow_stable", "--ros-args", "-p", f"revolutions:={REVOLUTIONS}", "-p", "ack_window:=3",
            "-p", "wait_for_ackers:=2"]
    for p in params:
        args += ["-p", p]
    sim = procs.python(SIM, *args, name="sim")
    assert procs.wait(sim, 120) == 0, procs.log(sim)[-3000:]
    for proc in (recorder, monitor):
        proc.send_signal(signal.SIGINT)
        assert procs.wait(proc, 30) == 0, procs.log(proc)[-3000:]
    separate = _read(bag)
    for topic in SAMPLE_TOPICS:
        assert _decoded(separate, topic) == _decoded(stack, topic), topic


#: about 2,000 samples per wall second: time to switch the sensor on while the run goes on
RTF = 2000.0 * 86164.0905 / 360.0


@pytest.mark.parametrize("how", ["gyro_stack", "separate processes"])
def test_a_sensor_switched_on_during_the_run_starts_a_complete_truth(how, rclpy_node, procs, tmp_path):
    """The truth topic appears with the first sensor term at runtime: from its first sample on, the
    bag has every sample's truth once (the simulator holds until the new publisher has matched the
    recorder; in gyro_stack the recorder takes it from the in-process bus only), nothing stalls,
    and the measurement turns noisy from there."""
    from rclpy.parameter_client import AsyncParameterClient
    from sensor_msgs.msg import JointState
    from support import Collector, set_parameters, wait_until

    from gyro_sim.ros.qos import DATA_QOS

    bag = tmp_path / "bag"
    common = ["-p", "revolutions:=20", "-p", f"real_time_factor:={RTF!r}"]
    if how == "gyro_stack":
        sim = procs.python(STACK, "--quiet", "--scenario", "moscow_stable", "--revolutions", "20", "-o", str(bag),
                           "--no-plot", "--json", f"--set=real_time_factor={RTF!r}", "--set=hold_revolutions=1000",
                           name="stack")
        recorder = None
    else:
        recorder = procs.python(RECORD, "-o", str(bag), name="record")
        sim = procs.python(SIM, "--scenario", "moscow_stable", "--ros-args", *common, "-p", "wait_for_ackers:=1",
                           name="sim")
    gimbal = Collector(rclpy_node, JointState, "/gyro/gimbal", DATA_QOS)
    wait_until(rclpy_node, lambda: len(gimbal.messages) >= 300 or sim.poll() is not None, 60, "300 samples")
    client = AsyncParameterClient(rclpy_node, SIM_NODE)
    assert client.wait_for_services(10.0)
    results = set_parameters(rclpy_node, client, noise_sigma_rad=[1e-3, 1e-3], drop_probability=0.3)
    assert all(r.successful for r in results), results
    assert procs.wait(sim, 120) == 0, procs.log(sim)[-3000:]
    if recorder is not None:
        recorder.send_signal(signal.SIGINT)
        assert procs.wait(recorder, 30) == 0, procs.log(recorder)[-3000:]
    messages = _read(bag)
    values = _values(revolutions=20)
    dt_ns = sample_period_s(values) * 1e9
    n = len(messages["/clock"])
    assert n == 20 * 360
    truth = _joint_states(messages, "/gyro/gimbal_truth")
    first = int(round(_stamp(truth[0]) / dt_ns))
    assert 300 <= first < n  # switched on while the run went on
    assert [int(round(_stamp(m) / dt_ns)) for m in truth] == list(range(first, n + 1))  # every one, once
    measured = _joint_states(messages, "/gyro/gimbal")
    index = [int(round(_stamp(m) / dt_ns)) for m in measured]
    assert index[:first - 1] == list(range(1, first))  # nothing dropped before
    after = [m for i, m in zip(index, measured) if i >= first]
    p = 0.3
    rate = 1 - len(after) / (n + 1 - first)
    assert abs(rate - p) <= Z * math.sqrt(p * (1 - p) / (n + 1 - first)), rate
    by_stamp = {_stamp(t): t for t in truth}
    assert all(tuple(m.position) != tuple(by_stamp[_stamp(m)].position) for m in after)
