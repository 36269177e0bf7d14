"""gyro_replay as a real process on this session's isolated domain, into subscribers in the test process.

Bags are written with the library from messages serialized by rosbags
(bag_support).  The subscriber acknowledges like the monitor
(gyro_sim.ros.flow.Acker) and is made slow on purpose, so at --rate 0 only
the ack window keeps it from losing messages.
"""

from __future__ import annotations

import subprocess
import sys
import time

from bag_support import DT_NS, sample_stream, write_bag
from support import wait_until

REPLAY = "gyro_sim.ros.replay_node"


class _Subscriber:
    """Collects /clock, /gyro/gimbal and /gyro/config; acks /gyro/gimbal stamps after a slow callback."""

    def __init__(self, node, slow_s: float = 0.0, ack: bool = True):
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String

        from gyro_sim.ros.flow import Acker
        from gyro_sim.ros.qos import DATA_QOS, LATCHED_QOS
        from gyro_sim.stamps import stamp_ns

        self.clock, self.gimbal, self.config, self.arrival = [], [], [], []
        self._acker = Acker(node) if ack else None
        self._slow_s = slow_s

        def on_gimbal(msg):
            time.sleep(self._slow_s)  # a deliberately slow consumer (load), not a synchronisation
            t = stamp_ns(msg.header.stamp)
            self.gimbal.append((t, list(msg.position)))
            self.arrival.append(time.monotonic())
            if self._acker is not None:
                self._acker.processed(t)

        node.create_subscription(Clock, "/clock", lambda m: self.clock.append(stamp_ns(m.clock)), DATA_QOS)
        node.create_subscription(JointState, "/gyro/gimbal", on_gimbal, DATA_QOS)
        node.create_subscription(String, "/gyro/config", lambda m: self.config.append(m.data), LATCHED_QOS)


def _replay(procs, ros_env, *args):
    return procs.python(REPLAY, *map(str, args), name="replay", env=ros_env)


def test_rate_zero_is_lossless_and_in_order(tmp_path, ros_env, procs, rclpy_node):
    n = 1500  # more than the window (200) and the queue depth (1000): only acks prevent losses
    bag = tmp_path / "bag"
    write_bag(bag, sample_stream(n))
    sub = _Subscriber(rclpy_node, slow_s=0.0005)
    proc = _replay(procs, ros_env, bag, "--rate", "0", "--wait-for-ackers", "1")
    wait_until(rclpy_node, lambda: len(sub.gimbal) >= n or proc.poll() is not None, 120, "the replayed samples")
    wait_until(rclpy_node, lambda: proc.poll() is not None, 30, "gyro_replay to exit")
    assert proc.returncode == 0, procs.log(proc)
    assert [t for t, _ in sub.gimbal] == [i * DT_NS for i in range(1, n + 1)]  # every one, in order, stamps kept
    assert sub.gimbal[-1][1] == [0.001 * n, -0.5 + 1e-4 * n]
    assert sub.clock == [i * DT_NS for i in range(1, n + 1)]
    assert sub.config == ["gyro_sim:\n  m21: 0.1\n"]
    assert f"published {2 * n + 1} messages" in procs.log(proc, "out")


def test_an_acknowledger_found_before_its_reader_matched_gets_every_sample(tmp_path, ros_env, procs, rclpy_node):
    """A monitor's ack writer is on the graph before its sample reader has matched the replay's writer (a
    monitor still setting up, or discovery under load): the replay waits for its "ready", as the
    simulator's start gate does, instead of playing into nobody and then waiting for its acks for ever."""
    from sensor_msgs.msg import JointState

    from gyro_sim.ros.flow import Acker
    from gyro_sim.ros.qos import DATA_QOS
    from gyro_sim.stamps import stamp_ns

    n = 600  # more than the window (200): samples played before the reader matched would fill it for good
    bag = tmp_path / "bag"
    write_bag(bag, sample_stream(n))
    readers, stamps = [], []
    acker = Acker(rclpy_node, ready=lambda: [r.get_publisher_count() for r in readers] or [0])

    def on_gimbal(msg):
        stamps.append(stamp_ns(msg.header.stamp))
        acker.processed(stamps[-1])

    proc = _replay(procs, ros_env, bag, "--rate", "0", "--wait-for-ackers", "1")
    wait_until(rclpy_node, lambda: "acknowledging subscribers: /" in procs.log(proc), 60, "the replay to find us")
    later = time.monotonic() + 1.0  # the reader comes a second after the ack writer was found
    wait_until(rclpy_node, lambda: time.monotonic() >= later, 5, "a second")
    readers.append(rclpy_node.create_subscription(JointState, "/gyro/gimbal", on_gimbal, DATA_QOS))
    wait_until(rclpy_node, lambda: len(stamps) >= n or proc.poll() is not None, 60, "the replayed samples")
    wait_until(rclpy_node, lambda: proc.poll() is not None, 30, "gyro_replay to exit")
    assert proc.returncode == 0, procs.log(proc)
    assert stamps == [i * DT_NS for i in range(1, n + 1)]


def test_recorded_timing_scaled_by_rate_and_latched_config(tmp_path, ros_env, procs, rclpy_node):
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
    from std_msgs.msg import String

    from gyro_sim.ros.qos import LATCHED_QOS

    # sample_stream logs one sample per 1 ms: 400 samples span 0.4 s; at --rate 0.5 that is 0.8 s.
    bag = tmp_path / "bag"
    write_bag(bag, sample_stream(400))
    sub = _Subscriber(rclpy_node)
    late = []
    proc = _replay(procs, ros_env, bag, "--rate", "0.5", "--topics", "/gyro/gimbal", "/gyro/config",
                   "--wait-for-ackers", "1")
    wait_until(rclpy_node, lambda: sub.gimbal or proc.poll() is not None, 60, "the first sample")
    # The config went out before the first sample; a subscriber joining now still gets it
    # only because the replayed publisher is transient local, as recorded.
    qos = {t: rclpy_node.get_publishers_info_by_topic(t)[0].qos_profile for t in ("/gyro/config", "/gyro/gimbal")}
    rclpy_node.create_subscription(String, "/gyro/config", late.append, LATCHED_QOS)
    wait_until(rclpy_node, lambda: proc.poll() is not None, 60, "gyro_replay to exit")
    assert proc.returncode == 0, procs.log(proc)
    assert qos["/gyro/config"].durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert qos["/gyro/gimbal"].durability == DurabilityPolicy.VOLATILE
    assert qos["/gyro/gimbal"].reliability == ReliabilityPolicy.RELIABLE
    assert [m.data for m in late] == ["gyro_sim:\n  m21: 0.1\n"]
    assert len(sub.gimbal) == 400 and sub.clock == []  # /clock was not selected
    span = sub.arrival[-1] - sub.arrival[0]
    assert 0.7 < span < 3.0, f"400 samples over 0.4 s of bag took {span:.2f} s at rate 0.5"


def test_damaged_bag_is_refused_in_one_line_and_salvage_plays_the_intact_part(tmp_path, ros_env, procs, rclpy_node):
    n = 300
    bag = tmp_path / "cut"
    records = sample_stream(n)
    write_bag(bag, records, chunk_bytes=4000)
    data = (bag / "cut_0.mcap").read_bytes()
    (bag / "cut_0.mcap").write_bytes(data[: len(data) // 2])
    t0 = time.monotonic()
    out = subprocess.run([sys.executable, "-m", REPLAY, str(bag), "--rate", "0"], capture_output=True, text=True,
                         timeout=60, env=ros_env)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.count("\n") == 1 and "cut_0.mcap: truncated (no MCAP footer" in out.stderr, out.stderr
    assert time.monotonic() - t0 < 30
    for args, message in [([str(tmp_path / "none")], "no such bag"),
                          ([str(bag), "--rate", "-1"], "--rate must be a finite number >= 0"),
                          ([str(bag), "--salvage", "--topics", "/nope"], "no topic /nope in the bag")]:
        out = subprocess.run([sys.executable, "-m", REPLAY, *args], capture_output=True, text=True, timeout=60,
                             env=ros_env)
        assert out.returncode == 2 and message in out.stderr and "Traceback" not in out.stderr, out.stderr
    from gyro_sim.recording import BagReader

    with BagReader(bag, salvage=True) as r:
        intact = r.counts["/gyro/gimbal"]
    assert 0 < intact < n
    sub = _Subscriber(rclpy_node)
    proc = _replay(procs, ros_env, bag, "--rate", "0", "--salvage", "--wait-for-ackers", "1")
    wait_until(rclpy_node, lambda: proc.poll() is not None, 60, "gyro_replay --salvage to exit")
    assert proc.returncode == 0, procs.log(proc)
    wait_until(rclpy_node, lambda: len(sub.gimbal) >= intact, 10, "the intact samples")
    assert [t for t, _ in sub.gimbal] == [i * DT_NS for i in range(1, intact + 1)]
    assert "salvaging" in procs.log(proc)
