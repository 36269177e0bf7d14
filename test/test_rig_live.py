"""The monitor live on a rig driver's topic: ``gyro_replay --wait-for-ackers 1`` of a foreign MCAP bag into
``gyro_monitor --params FILE --topic /rig/joint_states --joints outer,inner``, real processes over DDS.

The bag is test_rig_monitor's simulated run (the simulator seen through its sensor model, irregular
stamps, drops, a gap, epoch stamps, encoders wrapped): two days, 120 s sampling, more samples than a
subscriber's queue holds, so that only gyro_replay's pacing by the driver's topic keeps them all.
Live, every sample is used, and the final fitted cycle is the one ``gyro_monitor --bag`` gives.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from support import refusal_in_one_line, wait_until
from test_rig_monitor import EPOCH_S, INSTRUMENT, _simulated_run
from test_rigdata import _write_bag

from gyro_sim.app.monitor import main
from gyro_sim.rigdata import BranchTracker, Unwrapping, onto_branch
from gyro_sim.topics import DATA_DEPTH

TOPIC = "/rig/joint_states"
REPO = Path(__file__).resolve().parents[1]
#: live and offline answers agree to this (issue 19)
SAME_DEG = 0.02


@pytest.fixture(scope="module")
def driver_bag(tmp_path_factory):
    """(bag, instrument file, samples in the bag, the offline --json answer)."""
    d = tmp_path_factory.mktemp("driver")
    # more samples than a subscriber's queue (DATA_DEPTH): at --rate 0 only the acknowledgements keep them
    _values, t_s, a1, a2 = _simulated_run(dt_s=120.0)
    msgs = [(int(round((EPOCH_S + t) * 1e9)) + 1000, int(round((EPOCH_S + t) * 1e9)), ("wheel", "inner", "outer"),
             (0.0, y, math.remainder(x, 2 * math.pi))) for t, x, y in zip(t_s, a1, a2)]
    assert len(msgs) > DATA_DEPTH
    _write_bag(d / "bag", "mcap", {TOPIC: msgs})
    (d / "instrument.yaml").write_text(INSTRUMENT)
    proc = subprocess.run([sys.executable, "-m", "gyro_sim.app.monitor", "--bag", str(d / "bag"), "--params",
                           str(d / "instrument.yaml"), "--topic", TOPIC, "--joints", "outer,inner", "--json"],
                          capture_output=True, text=True, timeout=300, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    offline = json.loads(proc.stdout)
    assert offline["fitted_cycle"]["status"] == "ok", offline["fitted_cycle"]["message"]
    return d / "bag", d / "instrument.yaml", len(msgs), offline


def test_the_live_branch_tracker_unwraps_as_the_offline_reader():
    rng = np.random.default_rng(2)
    t = np.cumsum(rng.uniform(60, 600, 400))
    t[200:] += 9 * 3600  # a gap the free rotation bridges
    a1 = -1.0 + 7.29e-5 * (t - t[0])
    a2 = np.radians(80.0 + 20.0 * np.sin(t / 5e4))  # past 90 degrees: the flipped pose
    wrapped = np.remainder(a1 + math.pi, 2 * math.pi)
    how = Unwrapping()
    b1, b2 = onto_branch(t, wrapped, a2, how)
    tracker = BranchTracker(how)
    live = np.array([tracker(float(x), float(y), float(z)) for x, y, z in zip(t, wrapped, a2)])
    assert np.array_equal(live[:, 0], b1) and np.array_equal(live[:, 1], b2)


@pytest.mark.parametrize("source", ["unstamped", "from_zero", "epoch"])
def test_a_live_rig_times_a_driver_that_stamps_nothing_by_arrival(tmp_path, source):
    """Two zero stamps in a row: each message's arrival is its time (what rosbag2 records as the receive
    time, which the offline reader takes for a zero stamp).  A stream that starts at 0 and goes on
    (this project's bags, gyro_import's) keeps its stamps, as does one in epoch time."""
    from gyro_monitor.session import MonitorSession, Outputs
    from gyro_sim.rigdata import LiveRig, load_instrument

    class Processed(Outputs):
        def __init__(self):
            self.stamps = []

        def processed(self, t_ns):
            self.stamps.append(t_ns)

    (tmp_path / "instrument.yaml").write_text(INSTRUMENT)
    out = Processed()
    session = MonitorSession({}, outputs=out, gaps_are_errors=False)
    rig = LiveRig(session, load_instrument(tmp_path / "instrument.yaml"), ("outer", "inner"))
    _values, t_s, a1, a2 = _simulated_run(hours=2.0, dt_s=240.0)
    arrivals = [int(round((EPOCH_S + 3.0 + t) * 1e9)) for t in t_s]  # 3 s of transport after the stamp
    stamps = {"unstamped": [0] * len(t_s), "from_zero": [int(round(t * 1e9)) for t in t_s],
              "epoch": [int(round((EPOCH_S + t) * 1e9)) for t in t_s]}[source]
    for stamp, arrival, x, y in zip(stamps, arrivals, a1, a2):
        rig.on_message(stamp, ("inner", "outer"), (y, x), arrival)
    rig.release()
    counters = session.estimator.counters
    assert counters["samples_used"] == len(t_s) and counters["duplicate_stamps"] == 0, counters
    assert rig.unstamped is (source == "unstamped")
    assert [rig.stamp_ns(t) for t in out.stamps] == (arrivals if source == "unstamped" else stamps)


def test_a_drivers_bag_is_replayed_paced_by_its_joint_state_topic(tmp_path):
    from gyro_sim.errors import RigDataError
    from gyro_sim.recording.metadata import TopicInfo
    from gyro_sim.ros.replay_node import sample_topic

    def info(name, kind="sensor_msgs/msg/JointState"):
        return name, TopicInfo(name=name, type=kind, serialization_format="cdr")

    driver = dict([info(TOPIC), info("/rig/temperature", "sensor_msgs/msg/Temperature")])
    assert sample_topic(driver, list(driver), "bag", required=True) == TOPIC
    own = dict([info("/gyro/gimbal"), info("/gyro/gimbal_truth"), info(TOPIC)])
    assert sample_topic(own, list(own), "bag", required=True) is None  # this project's: gyro/gimbal, as always
    two = dict([info(TOPIC), info("/rig2/joint_states")])
    assert sample_topic(two, list(two), "bag", required=False) is None
    assert sample_topic(two, [TOPIC], "bag", required=True) == TOPIC
    with pytest.raises(RigDataError, match="2 sensor_msgs/msg/JointState topics, play one with --topics: "
                                           "/rig/joint_states, /rig2/joint_states"):
        sample_topic(two, list(two), "bag", required=True)


def _diagnostics(node):
    from diagnostic_msgs.msg import DiagnosticArray

    seen = []

    def on(array):
        for status in array.status:
            if status.name == "gyro_monitor":
                seen.append({**{kv.key: kv.value for kv in status.values}, "message": status.message,
                             "level": status.level[0] if isinstance(status.level, bytes) else int(status.level)})

    node.create_subscription(DiagnosticArray, "/diagnostics", on, 50)
    return seen


def _replay_into(monitor_args, driver_bag, rclpy_node, procs):
    """Replay the bag into a live monitor started with ``monitor_args``; its last diagnostics once its
    final fit uses what the offline one used."""
    bag, _inst, n, offline = driver_bag
    seen = _diagnostics(rclpy_node)
    monitor = procs.python("gyro_sim.app.monitor", *monitor_args, name="monitor")
    wait_until(rclpy_node, lambda: rclpy_node.count_publishers("/gyro/ack") >= 1 or monitor.poll() is not None,
               30, "the monitor's gyro/ack")
    assert monitor.poll() is None, procs.log(monitor)
    replay = procs.python("gyro_sim.ros.replay_node", str(bag), "--rate", "0", "--wait-for-ackers", "1",
                          name="replay")
    wait_until(rclpy_node, lambda: replay.poll() is not None, 120, "the replay to finish")
    assert replay.returncode == 0, procs.log(replay)
    used = offline["fitted_cycle"]["revolutions_used"]

    def final():
        last = seen[-1] if seen else {}
        return (int(last.get("samples_used", -1)) == n
                and abs(float(last.get("fitted_revolutions_used", "nan")) - used) < 1e-6)

    wait_until(rclpy_node, final, 90, f"diagnostics with all {n} samples used and the final fit "
               f"(last: {seen[-1] if seen else None})")
    assert monitor.poll() is None, procs.log(monitor)
    return seen[-1], offline


@pytest.mark.ros
def test_a_replayed_driver_bag_into_the_live_monitor_uses_every_sample_and_gives_the_offline_cycle(
        driver_bag, rclpy_node, procs):
    _bag, inst, n, _ = driver_bag
    last, offline = _replay_into(["--params", str(inst), "--topic", TOPIC, "--joints", "outer,inner"],
                                 driver_bag, rclpy_node, procs)
    assert int(last["samples_received"]) == n
    assert abs(float(last["fitted_rho_deg"]) - offline["fitted_cycle"]["mean_rho_deg"]) < SAME_DEG, last
    print(f"live {last['fitted_rho_deg']} offline {offline['fitted_cycle']['mean_rho_deg']}")
    assert last["state"] == offline["verdict"] and int(last["revolutions"]) == offline["revolutions"]
    assert last["judged_against"] == "fitted"  # each revolution judged on its own fit, in line as offline
    # a rig's sensor drops samples and its log has a gap: counted, no error live (the simulator's would be)
    assert int(last["gaps"]) > 0 and offline["counters"]["gaps"] > 0 and last["level"] < 2, last


@pytest.mark.ros
def test_the_same_with_plain_ros_args(driver_bag, rclpy_node, procs):
    _bag, inst, n, _ = driver_bag
    last, offline = _replay_into(["--ros-args", "-p", f"instrument:={inst}", "-r", f"gyro/gimbal:={TOPIC}",
                                  "-p", "joints:=[outer, inner]"], driver_bag, rclpy_node, procs)
    assert abs(float(last["fitted_rho_deg"]) - offline["fitted_cycle"]["mean_rho_deg"]) < SAME_DEG, last


@pytest.mark.ros
@pytest.mark.parametrize("offer", ["reliable", "best_effort"])
def test_a_live_monitor_times_an_unstamped_driver_by_arrival(tmp_path, rclpy_node, procs, offer):
    """A driver publishing JointState with zero header stamps, live from this process: every message is a
    sample at its arrival (the node passes rclpy's received_timestamp), none a repeated stamp.  A driver
    that offers best effort (SensorDataQoS) is read best effort: a reliable reader would never match it."""
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState

    from gyro_sim.ros.qos import DATA_QOS

    (tmp_path / "instrument.yaml").write_text(INSTRUMENT)
    _values, _t, a1, a2 = _simulated_run(hours=2.0, dt_s=240.0)
    n = len(a1)
    seen = _diagnostics(rclpy_node)
    pub = rclpy_node.create_publisher(JointState, TOPIC, DATA_QOS if offer == "reliable" else qos_profile_sensor_data)
    monitor = procs.python("gyro_sim.app.monitor", "--params", str(tmp_path / "instrument.yaml"), "--topic", TOPIC,
                           "--joints", "outer,inner", name="monitor")
    wait_until(rclpy_node, lambda: pub.get_subscription_count() >= 1 or monitor.poll() is not None, 30,
               "the monitor's subscription")
    assert monitor.poll() is None, procs.log(monitor)
    for x, y in zip(a1, a2):
        pub.publish(JointState(name=["outer", "inner"], position=[float(x), float(y)]))  # header stamp 0
        later = time.monotonic() + 0.05  # a driver's pace: the arrivals are the samples' times
        wait_until(rclpy_node, lambda: time.monotonic() >= later, 5, "the next message's time")

    def counted():
        return bool(seen) and int(seen[-1].get("samples_received", -1)) == n

    wait_until(rclpy_node, counted, 60, f"diagnostics with {n} samples received (last: {seen[-1] if seen else None})")
    last = seen[-1]
    assert int(last["samples_used"]) == n and int(last["duplicate_stamps"]) == 0, last
    assert ("offers best effort: reading it best effort" in procs.log(monitor)) == (offer == "best_effort")


@pytest.mark.parametrize("args, words", [
    (["--params", "inst.yaml", "--joints", "outer"], "--joints outer: give two different names"),
    (["--params", "inst.yaml", "--joints", "outer,outer"], "--joints outer,outer: give two different names"),
    (["--csv", "log.csv", "--params", "inst.yaml", "--topic", TOPIC], "--topic reads a JointState topic"),
    (["--topic", TOPIC], "--topic needs --params FILE"),
    (["--params", "inst.yaml", "--topic", "rig/joint_states"], "give a full name, like /rig/joint_states"),
    (["--bag", "b", "--params", "inst.yaml", "--set", "joints=[a, b]"], "--set joints: a node's parameter"),
])
def test_bad_live_flags_are_one_line_and_exit_2(tmp_path, capsys, monkeypatch, args, words):
    monkeypatch.chdir(tmp_path)
    err = refusal_in_one_line(main, args, capsys)
    assert words in err, err


@pytest.mark.ros
@pytest.mark.parametrize("args, words", [
    (["--params", "missing.yaml", "--topic", TOPIC], "missing.yaml"),
    (["--ros-args", "-p", "instrument:=inst.yaml", "-p", "joints:=[outer, inner, wheel]"],
     "joints must name two joints, the outer and the inner ring, got 3"),
    (["--ros-args", "-p", "joints:=[outer, inner]"], "joints outer, inner: give the instrument too"),
    (["--ros-args", "-p", "instrument:=inst.yaml", "-p", "m21:=0.1"], "the instrument file gives the gyroscope's"),
])
def test_a_live_monitor_refuses_a_bad_instrument_or_joints(tmp_path, args, words):
    (tmp_path / "inst.yaml").write_text(INSTRUMENT)
    proc = subprocess.run([sys.executable, "-m", "gyro_sim.app.monitor", *args], capture_output=True, text=True,
                          timeout=60, cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    assert len(proc.stderr.strip().splitlines()) == 1 and words in proc.stderr, proc.stderr
