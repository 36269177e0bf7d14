"""gyro_record as a real process on this session's isolated domain (test/conftest.py).

The test process publishes (JointState, Clock, Vector3Stamped, a latched
String) the way the simulator does, paced by the recorder's own acks
through gyro_sim.ros.flow.AckTracker; or the real simulator runs.  Every
message published must be in the bag, bytes decoding to the values sent.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Dict

import pytest
from bag_support import TYPESTORE
from support import Collector, wait_until

from gyro_sim.errors import BagError
from gyro_sim.recording import BagReader

RECORD = "gyro_sim.ros.record_node"
DT_NS = 10_000_000
SAMPLE_TOPICS = ("/clock", "/gyro/gimbal", "/gyro/spin_axis")


def _publishers(node):
    from geometry_msgs.msg import Vector3Stamped
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from gyro_sim.ros.qos import DATA_QOS, LATCHED_QOS

    return {
        "/clock": node.create_publisher(Clock, "/clock", DATA_QOS),
        "/gyro/gimbal": node.create_publisher(JointState, "/gyro/gimbal", DATA_QOS),
        "/gyro/spin_axis": node.create_publisher(Vector3Stamped, "/gyro/spin_axis", DATA_QOS),
        "/gyro/config": node.create_publisher(String, "/gyro/config", LATCHED_QOS),
    }


def _publish_samples(node, pubs, tracker, first: int, last: int, window: int = 50) -> None:
    """Samples first..last on the three per-sample topics, never more than ``window`` ahead of the acks."""
    import rclpy
    from geometry_msgs.msg import Vector3Stamped
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from gyro_sim.stamps import to_time

    for i in range(first, last + 1):
        deadline = time.monotonic() + 20
        while True:
            slowest = tracker.slowest_ns((i - 1) * DT_NS)
            if slowest is not None and (i - 1) - slowest // DT_NS < window:
                break
            assert time.monotonic() < deadline, f"no acks from gyro_record (slowest {slowest})"
            rclpy.spin_once(node, timeout_sec=0.01)
        t = i * DT_NS
        c = Clock()
        to_time(t, c.clock)
        j = JointState(name=["alpha1", "alpha2"], position=[0.001 * i, -0.002 * i], velocity=[0.5, 0.25])
        to_time(t, j.header.stamp)
        a = Vector3Stamped()
        to_time(t, a.header.stamp)
        a.vector.x, a.vector.y, a.vector.z = 0.6, 0.0, 0.8
        pubs["/clock"].publish(c)
        pubs["/gyro/gimbal"].publish(j)
        pubs["/gyro/spin_axis"].publish(a)
        if i % 20 == 0:
            rclpy.spin_once(node, timeout_sec=0.0)


def _start_recorder(procs, ros_env, bag: Path, rclpy_node, *topics: str):
    proc = procs.python(RECORD, "-o", str(bag), *topics, name="record", env=ros_env)
    # Ready when it subscribes to the per-sample topics and acks on /gyro/ack.
    wait_until(rclpy_node, lambda: all(rclpy_node.count_subscribers(t) >= 1
                                       for t in ("/clock", "/gyro/gimbal", "/gyro/spin_axis"))
               and rclpy_node.count_publishers("/gyro/ack") >= 1, 20, "gyro_record to subscribe")
    return proc


def _on_disk(mcap: Path, topic: str) -> int:
    """Messages of ``topic`` in the closed chunks of a bag still being written (0 before its first chunk)."""
    if not mcap.is_file():
        return 0
    try:
        with BagReader(mcap, salvage=True) as r:
            return sum(1 for _ in r.messages([topic]))
    except BagError:
        return 0


def _recorded(statuses) -> Dict[str, str]:
    """The per-topic counts in gyro_record's latest /diagnostics status ({} before the first)."""
    for array in reversed(statuses):
        for status in array.status:
            if status.name == "gyro_record":
                return {kv.key: kv.value for kv in status.values}
    return {}


def _check_bag(bag: Path, n: int) -> None:
    """CRC-validated strict read: every sample once, in order, decoding to what was sent."""
    with BagReader(bag) as r:
        assert r.counts["/clock"] == n and r.counts["/gyro/gimbal"] == n and r.counts["/gyro/spin_axis"] == n
        assert r.counts["/gyro/config"] == 1
        gimbal = [m for m in r.messages(["/gyro/gimbal"])]
        r.verify()
    for i, m in enumerate(gimbal, start=1):
        msg = TYPESTORE.deserialize_cdr(m.data, "sensor_msgs/msg/JointState")
        assert list(msg.name) == ["alpha1", "alpha2"]
        assert list(msg.position) == [0.001 * i, -0.002 * i]  # the bytes sent, so exact
        # publish time = the header stamp (sim time); log time = receive (wall) time.
        assert m.publish_time_ns == i * DT_NS
        assert abs(m.log_time_ns - time.time_ns()) < 600e9


def test_help_and_refusals(tmp_path, ros_env):
    run = lambda *a: subprocess.run([sys.executable, "-m", RECORD, *a], capture_output=True, text=True,
                                    timeout=60, env=ros_env)
    out = run("--help")
    assert out.returncode == 0 and "-o DIR" in out.stdout and "--recover" in out.stdout
    (tmp_path / "taken").mkdir()
    for args, message in [
        (["-o", str(tmp_path / "taken")], "exists already; a bag is never overwritten"),
        ([], "the bag directory is required: -o DIR"),
        (["-o", str(tmp_path / "x"), "gyro/gimbal"], "is not an absolute topic name"),
        (["--recover", str(tmp_path / "none")], "not a bag directory"),
    ]:
        out = run(*args)
        assert out.returncode == 2, (args, out.stderr)
        assert len(out.stderr.strip().splitlines()) == 1 and message in out.stderr, out.stderr
        assert "Traceback" not in out.stderr
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_every_published_message_is_in_the_bag(tmp_path, ros_env, procs, rclpy_node, stop):
    from std_msgs.msg import String

    from gyro_sim.ros.flow import AckTracker

    bag = tmp_path / "rec"
    pubs = _publishers(rclpy_node)
    tracker = AckTracker(rclpy_node)
    proc = _start_recorder(procs, ros_env, bag, rclpy_node)
    pubs["/gyro/config"].publish(String(data="gyro_sim:\n  m21: 0.1\n"))
    statuses = []
    from diagnostic_msgs.msg import DiagnosticArray

    rclpy_node.create_subscription(DiagnosticArray, "/diagnostics", statuses.append, 10)
    n = 600
    _publish_samples(rclpy_node, pubs, tracker, 1, n)
    # The recorder acknowledges the last sample on all three topics: it has written them all.
    wait_until(rclpy_node, lambda: tracker.slowest_ns(n * DT_NS) == n * DT_NS, 20, "the ack of the last sample")
    assert "/gyro_record" in tracker.ackers()
    wait_until(rclpy_node, lambda: any(s.name == "gyro_record" and "600" in [v.value for v in s.values]
                                       for a in statuses for s in a.status), 10, "diagnostics with the counts")
    proc.send_signal(stop)
    assert procs.wait(proc, 20) == 0, procs.log(proc)
    out = procs.log(proc, "out")
    assert "  /gyro/gimbal  600" in out and "  /clock  600" in out
    _check_bag(bag, n)


def test_sigkill_then_recover_keeps_the_closed_chunks(tmp_path, ros_env, procs, rclpy_node):
    from gyro_sim.ros.flow import AckTracker

    bag = tmp_path / "killed"
    pubs = _publishers(rclpy_node)
    tracker = AckTracker(rclpy_node)
    proc = _start_recorder(procs, ros_env, bag, rclpy_node, "/clock", "/gyro/gimbal", "/gyro/spin_axis")
    _publish_samples(rclpy_node, pubs, tracker, 1, 300)
    wait_until(rclpy_node, lambda: tracker.slowest_ns(300 * DT_NS) == 300 * DT_NS, 20, "acks")
    # The writer's 1 s chunk age (checked by its 0.1 s flush timer) closes the chunk: on disk before the kill.
    wait_until(rclpy_node, lambda: _on_disk(bag / "killed_0.mcap", "/gyro/gimbal") >= 300, 20,
               "the chunk with the first 300 samples to be closed by age")
    _publish_samples(rclpy_node, pubs, tracker, 301, 400)
    proc.kill()
    proc.wait(10)
    assert not (bag / "metadata.yaml").exists()
    with pytest.raises(Exception, match="truncated"):
        BagReader(bag / "killed_0.mcap")
    out = subprocess.run([sys.executable, "-m", RECORD, "--recover", str(bag)], capture_output=True, text=True,
                         timeout=60, env=ros_env)
    assert out.returncode == 0, out.stderr
    assert "recovered" in out.stdout
    with BagReader(bag) as r:  # strict, CRCs on
        counts = r.counts
        gimbal = [TYPESTORE.deserialize_cdr(m.data, "sensor_msgs/msg/JointState") for m in r.messages(["/gyro/gimbal"])]
    assert 300 <= counts["/gyro/gimbal"] <= 400 and counts["/clock"] >= 300 and counts["/gyro/spin_axis"] >= 300
    assert [g.position[0] for g in gimbal] == [0.001 * i for i in range(1, len(gimbal) + 1)]


def test_real_simulator_is_recorded_losslessly(tmp_path, ros_env, procs, rclpy_node):
    """gyro_sim at real_time_factor 0 runs as fast as the recorder acknowledges; nothing is lost."""
    from diagnostic_msgs.msg import DiagnosticArray

    bag = tmp_path / "sim"
    statuses = Collector(rclpy_node, DiagnosticArray, "/diagnostics", 10).messages
    proc = _start_recorder(procs, ros_env, bag, rclpy_node)
    sim = procs.python("gyro_sim.ros.sim_node", "--ros-args", "-p", "revolutions:=2",
                       "-p", "samples_per_revolution:=360",
                       "-p", "wait_for_ackers:=1", name="sim", env=ros_env)
    assert procs.wait(sim, 120) == 0, procs.log(sim)
    wait_until(rclpy_node, lambda: all(_recorded(statuses).get(t) == "720" for t in SAMPLE_TOPICS), 20,
               "the recorder's counts of all 720 samples")
    proc.send_signal(signal.SIGINT)
    assert procs.wait(proc, 20) == 0, procs.log(proc)
    with BagReader(bag) as r:
        counts = r.counts
        stamps = [m.publish_time_ns for m in r.messages(["/clock"])]
    assert counts["/clock"] == counts["/gyro/gimbal"] == counts["/gyro/spin_axis"] == 720, counts
    assert counts["/gyro/config"] >= 1
    assert stamps == sorted(stamps) and len(set(stamps)) == 720 and stamps[0] > 0
