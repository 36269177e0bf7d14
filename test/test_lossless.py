"""The lossless promise, tested where it broke: the start gate, the gap report, a frozen
subscriber, a full disk.

Real processes on this session's domain; the acknowledgers that misbehave on purpose are real
rclpy nodes in the test process using the real :class:`gyro_sim.ros.flow.Acker`.
"""

from __future__ import annotations

import re
import shutil
import signal
import subprocess
import sys
import time

import pytest
from support import NO_FIT_ARGS, Collector, wait_until

from gyro_sim.model.stepper import sample_period_s, sample_stamp_ns
from gyro_sim.params import load_params_file, resolve
from gyro_sim.resources import scenario_file
from gyro_sim.ros.flow import Acker
from gyro_sim.ros.qos import DATA_QOS
from gyro_sim.sim_cli import EXIT_SHORT
from gyro_sim.stamps import stamp_ns
from gyro_sim.topics import DATA_DEPTH

SIM = "gyro_sim.ros.sim_node"
SPR = 90


def _dt_s() -> float:
    return sample_period_s(resolve(dict(load_params_file(scenario_file("moscow_stable")), samples_per_revolution=SPR)))


def _sim(procs, ros_env, *params: str, name: str = "sim"):
    args = ["--scenario", "moscow_stable", "--ros-args", "-p", f"samples_per_revolution:={SPR}"]
    for p in params:
        args += ["-p", p]
    return procs.python(SIM, *args, name=name, env=ros_env)


class ProbeAcker:
    """An acknowledging subscriber in the test process: acks every sample except those in ``skip``."""

    def __init__(self, node, subscribe: bool = True, skip=()):
        self.node = node
        self.acker = Acker(node)
        self.stamps = []
        self.skip = set(skip)
        self.sub = None
        if subscribe:
            self.subscribe()

    def subscribe(self) -> None:
        from sensor_msgs.msg import JointState

        self.sub = self.node.create_subscription(JointState, "/gyro/gimbal", self._on, DATA_QOS)

    def _on(self, msg) -> None:
        t = stamp_ns(msg.header.stamp)
        self.stamps.append(t)
        if len(self.stamps) not in self.skip:
            self.acker.processed(t)


def test_the_run_waits_for_an_acknowledgers_reader_not_for_a_probes(rclpy_node, procs, ros_env):
    """The 899-of-900: the start gate counted matched /gyro/gimbal readers, and a probe's reader
    (here a plain collector in this process, in test_faults' stale-SHM test the test's own) stood
    in for an acknowledger's that was not there yet.  The acknowledger then missed the first
    samples and still acked the last one.  Here its reader comes 3 s after its ack publisher:
    before the fix the run had started (and ended) by then; now it waits and loses nothing."""
    import rclpy

    probe = Collector(rclpy_node, __import__("sensor_msgs.msg", fromlist=["JointState"]).JointState,
                      "/gyro/gimbal", DATA_QOS).messages
    late_node = rclpy.create_node("lossless_late_reader")
    try:
        late = ProbeAcker(late_node, subscribe=False)
        sim = _sim(procs, ros_env, "revolutions:=1", "wait_for_ackers:=1")
        wait_until(rclpy_node, lambda: "acknowledging subscribers: /lossless_late_reader" in procs.log(sim), 40,
                   "the simulator to see the late reader's acknowledgements")
        # 3 s with the ack publisher up and the reader missing: the run must not start
        end = time.monotonic() + 3.0
        wait_until([rclpy_node, late_node], lambda: time.monotonic() > end or bool(probe), 10, "3 s")
        started_early = len(probe)
        late.subscribe()
        wait_until([rclpy_node, late_node], lambda: sim.poll() is not None, 60, "the simulator to finish")
        assert started_early == 0, f"the run started without the acknowledger's reader ({started_early} samples)"
        assert sim.returncode == 0, procs.log(sim)[-2000:]
        assert late.stamps == [sample_stamp_ns(i, _dt_s()) for i in range(1, SPR + 1)]
    finally:
        late_node.destroy_node()


class HoldingAcker(ProbeAcker):
    """Takes every sample but withholds its acks of samples ``hold`` (a range) until the first
    sample past it, then acks them all: dropped by the simulator for its silence, taken back with
    every sample processed."""

    def __init__(self, node, hold: range):
        super().__init__(node)
        self.hold, self.held = hold, []

    def _on(self, msg) -> None:
        t = stamp_ns(msg.header.stamp)
        self.stamps.append(t)
        if len(self.stamps) in self.hold:
            self.held.append(t)
            return
        for held in self.held:
            self.acker.processed(held)
        self.held = []
        self.acker.processed(t)


def test_one_acknowledger_short_and_one_dropped_that_caught_up_are_each_named(rclpy_node, procs, ros_env):
    """A subscriber that processed all but sample 17 acks the last stamp all the same; its count
    gives it away: the simulator names it, with how many it lacks, in an error line, and exits
    EXIT_SHORT.  Another withholds its acks of samples 50 to 299: the simulator, which may run
    only ``ack_window`` samples ahead of it, waits, drops it after ``ack_timeout_s``, and goes on;
    sample 300, published only after the drop, brings all of its acks, so it is taken back and
    named in a warning as having processed every sample after all.  A third, complete, is not
    named.  (The error and the warning come from one place in the simulator, where rclpy's logger
    once refused the second severity and killed the simulator at the end of its run.)"""
    import rclpy

    nodes = [rclpy.create_node(name) for name in ("lossless_full", "lossless_skipper", "lossless_sleeper")]
    revs, window, timeout_s = 6, 200, 3.0
    total = revs * SPR
    try:
        full, skipper = ProbeAcker(nodes[0]), ProbeAcker(nodes[1], skip={17})
        sleeper = HoldingAcker(nodes[2], hold=range(50, 300))
        assert 50 + window < 300 < total
        sim = _sim(procs, ros_env, f"revolutions:={revs}", "wait_for_ackers:=3", f"ack_window:={window}",
                   f"ack_timeout_s:={timeout_s}")
        wait_until([rclpy_node, *nodes], lambda: sim.poll() is not None, 90, "the simulator to finish")
        err = procs.log(sim)
        assert sim.returncode == EXIT_SHORT, err[-3000:]
        assert "Traceback" not in err, err[-3000:]
        assert len(full.stamps) == len(skipper.stamps) == len(sleeper.stamps) == total  # all got everything
        assert re.search(rf"\[ERROR\] .*/lossless_skipper is short by 1 of {total} samples \(processed {total - 1}",
                         err), err[-3000:]
        # at sample 249 (49 + window) unless a stall of this process had all three dropped before
        assert "dropping /lossless_sleeper: no acknowledgement for 3 s at sample" in err, err[-3000:]
        assert re.search(r"\[WARN\] .*/lossless_sleeper processed every sample after all "
                         rf"\(processed {total}, acked up to sample {total}; dropped: ", err), err[-3000:]
        assert "/lossless_full is short" not in err
        assert f"gyro_sim: error: acknowledging subscribers short: /lossless_skipper (1 of {total} samples)" in err
    finally:
        for node in nodes:
            node.destroy_node()


def _monitor_level(status_arrays) -> int:
    for array in reversed(status_arrays):
        for st in array.status:
            if st.name == "gyro_monitor":
                return st.level[0] if isinstance(st.level, bytes) else int(st.level)
    return -1


def _monitor_value(status_arrays, key: str) -> int:
    for array in reversed(status_arrays):
        for st in array.status:
            if st.name == "gyro_monitor":
                return int({kv.key: kv.value for kv in st.values}.get(key, 0))
    return 0


@pytest.mark.parametrize("timeout_s", [5.0, 0.0])
def test_a_frozen_monitor_is_named_once_then_dropped_or_waited_for(rclpy_node, procs, ros_env, timeout_s):
    """SIGSTOP on the monitor: the simulator says once whom it waits for.  With ack_timeout_s 5 it
    drops the monitor after 5 s and goes on; SIGCONT takes it back from its next ack, and the
    final report marks it dropped and short (it stayed frozen while more samples went out than
    its queue keeps), as does the monitor's own /diagnostics (ERROR: a gap).  With 0 the simulator
    waits as long as the monitor is frozen (6 s here, below the 20 s DDS lease after which the
    monitor would leave the graph) and nothing is lost."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rosgraph_msgs.msg import Clock
    from support import keep_all_qos

    diags = Collector(rclpy_node, DiagnosticArray, "/diagnostics", keep_all_qos()).messages
    published = [0]  # the last sample's stamp the simulator has published, as /clock shows it

    def on_clock(msg):
        published[0] = max(published[0], stamp_ns(msg.clock))

    rclpy_node.create_subscription(Clock, "/clock", on_clock, DATA_QOS)
    # the fitted cycle off: this test is about delivery (60 refits in the monitor's worker otherwise)
    monitor = procs.python("gyro_sim.app.monitor", *NO_FIT_ARGS, name="monitor", env=ros_env)
    revs = 60
    # paced at about 400 samples per wall second, so that the run outlasts the freeze
    rtf = 400 * 86164.0905 / SPR
    sim = _sim(procs, ros_env, f"revolutions:={revs}", "wait_for_ackers:=1", f"real_time_factor:={rtf}",
               f"ack_timeout_s:={timeout_s}")
    # under way: the estimator has taken samples (not only queued them before its configuration)
    wait_until(rclpy_node, lambda: _monitor_value(diags, "samples_used") > SPR, 60, "the monitor under way")
    mark = len(procs.log(sim))
    monitor.send_signal(signal.SIGSTOP)
    try:
        if timeout_s:
            wait_until(rclpy_node, lambda: "dropping /gyro_monitor" in procs.log(sim)[mark:], 30, "the drop")
            # it goes on without the monitor: 2 DATA_DEPTH samples more, more than the monitor's queue
            # and what the transport holds for a stopped process (socket buffers, shared-memory ports),
            # so the monitor will be short when it is taken back.  Counted, not timed: under load the
            # paced simulator fell behind its 400 samples/s, 3.5 s gave about 1150 samples, and the
            # monitor lost none.  At most 12 s: the whole freeze must stay below the 20 s DDS lease.
            at = int(re.search(r"dropping /gyro_monitor: .* at sample (\d+)", procs.log(sim)[mark:]).group(1))
            past = sample_stamp_ns(at + 2 * DATA_DEPTH, _dt_s())
            wait_until(rclpy_node, lambda: published[0] >= past, 12, f"{2 * DATA_DEPTH} samples past the drop")
        else:
            wait_until(rclpy_node, lambda: "waiting for acknowledgements" in procs.log(sim)[mark:], 30,
                       "the simulator to say whom it waits for")
            end = time.monotonic() + 6.0
            wait_until(rclpy_node, lambda: time.monotonic() > end, 10, "the freeze")
        assert sim.poll() is None, "the run ended while the monitor was frozen: make it longer"
        during = procs.log(sim)[mark:]
    finally:
        monitor.send_signal(signal.SIGCONT)
    assert during.count("waiting for acknowledgements") == 1, during
    assert "waiting for acknowledgements at sample" in during and "from: /gyro_monitor (acked sample" in during
    wait_until(rclpy_node, lambda: sim.poll() is not None, 120, "the simulator to finish")
    err = procs.log(sim)
    total = revs * SPR
    if timeout_s:
        assert during.count("dropping /gyro_monitor") == 1, during
        assert "/gyro_monitor acknowledges again" in err[mark:], err[-3000:]
        assert sim.returncode == EXIT_SHORT, err[-3000:]
        assert "/gyro_monitor is short by" in err and "dropped: no acknowledgement for 5 s" in err, err[-3000:]
        # The monitor can only see the gap in a sample published after it: Fast DDS 2.14 sometimes
        # delivers nothing more to a reader thawed after its writer overwrote what it had not
        # acknowledged (both transports: 1 run in 12 of each, 8 s freezes, the reader's queue empty
        # at every look; it had not recovered 30 s later).  The simulator's own count tells that
        # case apart: the monitor processed nothing published after the drop.
        processed = int(re.search(r"/gyro_monitor is short by \d+ of \d+ samples \(processed (\d+)", err).group(1))
        if processed <= at:
            pytest.xfail(f"Fast DDS delivered the thawed monitor nothing published after the drop (processed "
                         f"{processed}, dropped at sample {at}): a middleware stall, README 'Losses do not go "
                         "unnoticed'")
        # and the monitor itself says so: a gap in a live run is an ERROR on /diagnostics
        wait_until(rclpy_node, lambda: _monitor_level(diags) == 2, 20, "the monitor's ERROR for the gap")
        assert _monitor_value(diags, "missing_samples") > 0
    else:
        assert "dropping" not in during
        assert sim.returncode == 0, err[-3000:]
        wait_until(rclpy_node, lambda: _monitor_value(diags, "samples_used") == total, 30,
                   f"all {total} samples at the monitor")
        assert "is short" not in err and "dropping" not in err


@pytest.fixture
def small_disk(tmp_path):
    """A 1 MiB tmpfs at tmp_path/disk (we run as root here), unmounted afterwards."""
    disk = tmp_path / "disk"
    disk.mkdir()
    out = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(disk)], capture_output=True,
                         text=True)
    if out.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs: {out.stderr.strip() or out.returncode}")
    try:
        yield disk
    finally:
        if subprocess.run(["umount", str(disk)], capture_output=True).returncode != 0:
            subprocess.run(["umount", "-l", str(disk)], capture_output=True)


def test_a_full_disk_stops_the_recorder_cleanly_and_not_the_simulator(rclpy_node, procs, ros_env, tmp_path,
                                                                       small_disk):
    """The recorder writes to a 1 MiB tmpfs until it is full: one error line and a non-zero exit;
    the simulator goes on once the recorder has left (it is not waited for any more), finishes,
    and names the recorder short; the bag up to the last complete chunk is read by rosbags
    (after gyro_record --recover on a copy, when the full disk left no metadata.yaml)."""
    from rosbags.highlevel import AnyReader

    bag = small_disk / "full"
    recorder = procs.python("gyro_sim.ros.record_node", "-o", str(bag), "--compression", "none", name="record",
                            env=ros_env)
    revs = 100  # 9000 samples, about 3 MB uncompressed: three times the disk
    # paced (about 1,800 samples/s): the writer closes a chunk a second, so complete chunks are
    # on the disk before it fills; unpaced, a fast machine filled it within the first chunk and
    # the recovered bag was rightly empty (seen once in a local run)
    sim = _sim(procs, ros_env, f"revolutions:={revs}", "wait_for_ackers:=1", "real_time_factor:=1.7e6")
    code = procs.wait(recorder, 120)
    err = procs.log(recorder)
    assert code == 1, err[-3000:]
    errors = [line for line in err.splitlines() if "error" in line.lower()]
    assert len(errors) == 1 and errors[0].startswith("gyro_record: error: cannot write "), err[-3000:]
    assert "No space left on device" in err, err[-3000:]
    assert "Traceback" not in err
    assert procs.wait(sim, 120) == EXIT_SHORT, procs.log(sim)[-3000:]
    log = procs.log(sim)
    assert f"done: {revs * SPR} samples" in log and "/gyro_record is short by" in log, log[-3000:]

    copy = tmp_path / "copy" / "full"  # off the full disk, same name (metadata.yaml names the file)
    shutil.copytree(bag, copy)
    if not (copy / "metadata.yaml").exists():
        out = subprocess.run([sys.executable, "-m", "gyro_sim.ros.record_node", "--recover", str(copy)],
                             capture_output=True, text=True, timeout=60, env=ros_env)
        assert out.returncode == 0, out.stderr
    with AnyReader([copy]) as reader:
        conns = [c for c in reader.connections if c.topic == "/gyro/gimbal"]
        stamps = [reader.deserialize(raw, c.msgtype).header.stamp for c, _t, raw in reader.messages(connections=conns)]
    got = [s.sec * 1_000_000_000 + s.nanosec for s in stamps]
    assert len(got) > SPR, len(got)
    assert got == [sample_stamp_ns(i, _dt_s()) for i in range(1, len(got) + 1)]  # a gap-free prefix
