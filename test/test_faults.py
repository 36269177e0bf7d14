"""The stack broken on purpose: signals at random moments, a restarted simulator,
late subscribers, stale Fast DDS shared memory.

Everything runs for real in subprocesses on this session's claimed domain
(test/conftest.py).  The test process watches over DDS with one probe node
that only listens to ``/diagnostics``: the monitor's status (``samples_used``,
``state``, ``resets``) and the recorder's (messages per topic) arrive there
every wall second, so the probe never loads the data path it observes.

"Counts are consistent" means, for every bag: the three per-sample topics
hold a gap-free prefix ``1..n`` of the simulator's sample grid (stamps
``sample_stamp_ns(i, dt)``), within one sample of each other (a signal may
fall between the three publish calls of one sample); survivors of a fault
hold *every* sample the simulator published (it finishes by itself and
drains to them), and a victim holds a prefix of what the survivors hold.

The random moments come from the ``rng`` fixture (test/conftest.py): a seed
that a failure prints and ``GYRO_TEST_SEED`` sets, to replay a failure.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Dict, List, Optional

import pytest
from reference import EQUATORIAL_FIG2_4, MOSCOW_STABLE
from shm_ledger import LEDGER, shm_files
from support import NO_FIT_ARGS, Collector, keep_all_qos, scenario, wait_until

from gyro_sim.model.stepper import sample_period_s, sample_stamp_ns
from gyro_sim.recording import BagReader
from gyro_sim.sim_cli import EXIT_SHORT

RECORD = "gyro_sim.ros.record_node"
MONITOR = "gyro_sim.app.monitor"
SIM = "gyro_sim.ros.sim_node"
#: samples per revolution and revolutions of the fault runs: a few seconds at rate 0
SPR = 90
REVS = 50  # long enough (about 5 s) that the random moment falls inside the run
ACK_WINDOW = 200  # the simulator's default ack_window (gyro_sim/params.py)
#: sim seconds per wall second for PACED_RATE samples per second at SPR samples per revolution
PACED_RATE = 700
PACED_RTF = PACED_RATE * 86164.0905 / SPR  # sidereal day / SPR = one sample period
SIGNALS = {"SIGTERM": signal.SIGTERM, "SIGINT": signal.SIGINT, "SIGKILL": signal.SIGKILL}


class Status:
    """The latest /diagnostics status of the monitor and of the recorder."""

    def __init__(self, node):
        from diagnostic_msgs.msg import DiagnosticArray

        self.arrays = Collector(node, DiagnosticArray, "/diagnostics", keep_all_qos()).messages

    def values(self, name: str) -> Optional[Dict[str, str]]:
        for array in reversed(self.arrays):
            for status in array.status:
                if status.name == name:
                    return {kv.key: kv.value for kv in status.values}
        return None

    def monitored(self) -> int:
        v = self.values("gyro_monitor")
        return int(v.get("samples_used", 0)) if v else 0

    def recorded(self, topic: str = "/gyro/gimbal") -> int:
        v = self.values("gyro_record")
        return int(v.get(topic, 0)) if v else 0

    def mark(self) -> int:
        """Where the reports received so far end (for :meth:`settled`)."""
        return len(self.arrays)

    def settled(self, name: str, key: str, since: int) -> bool:
        """Two reports of ``name`` received after ``since`` give the same ``key``: that count has stopped
        (each node reports every wall second, idle or not)."""
        seen = [kv.value for array in self.arrays[since:] for status in array.status if status.name == name
                for kv in status.values if kv.key == key]
        return len(seen) >= 2 and seen[-1] == seen[-2]


def _no_traceback(procs, proc) -> None:
    err = procs.log(proc)
    assert "Traceback" not in err, f"{proc.log_name} printed a traceback:\n{err[-3000:]}"


def check_bag(bag: Path, dt_s: float, recovered: bool = False, spread: int = 1) -> int:
    """Strict (CRC-checked) read; every per-sample topic a gap-free prefix of the grid, the three
    at most ``spread`` samples apart. Returns the number of /gyro/gimbal samples.

    ``spread`` is 1 where the recording ended after the simulator (a signal may fall between
    its three publish calls), ACK_WINDOW for a recorder stopped mid-stream: it takes its
    three subscriptions' queues independently, and acknowledges (holds the simulator to)
    the least of the three.
    """
    with BagReader(bag) as r:
        r.verify()
        stamps = {t: [m.publish_time_ns for m in r.messages([t])]
                  for t in ("/clock", "/gyro/gimbal", "/gyro/spin_axis")}
        assert r.counts.get("/gyro/config", 0) >= 1 or recovered, r.counts
    lengths = {t: len(s) for t, s in stamps.items()}
    n = lengths["/gyro/gimbal"]
    for topic, s in stamps.items():
        assert s == [sample_stamp_ns(i, dt_s) for i in range(1, len(s) + 1)], f"{topic}: not a gap-free prefix"
    assert max(lengths.values()) - min(lengths.values()) <= spread, lengths
    return n


def _recover(bag: Path, ros_env) -> None:
    out = subprocess.run([sys.executable, "-m", RECORD, "--recover", str(bag)], capture_output=True, text=True,
                         timeout=60, env=ros_env)
    assert out.returncode == 0, out.stderr
    assert "Traceback" not in out.stderr


def short_lease_env(ros_env) -> Dict[str, str]:
    """The environment of a process that will be SIGKILLed: a 2 s DDS lease (test/short_lease.xml).

    A killed process sends no goodbye; its peers (the simulator's AckTracker
    among them) see it on the graph until its lease expires -- 20 s with
    Fast DDS' defaults, during which the simulator waits for its acks.
    """
    return dict(ros_env, FASTRTPS_DEFAULT_PROFILES_FILE=str(Path(__file__).with_name("short_lease.xml")))


def _start_stack(procs, ros_env, bag: Path, *sim_args: str, revolutions: int = REVS,
                 envs: Optional[Dict[str, Dict[str, str]]] = None, fitting: bool = False):
    """Simulator, monitor and recorder.  The monitor refits the cycle on its worker process only with
    ``fitting``: where it is the one signalled, or signalled with the others (its worker must wind
    down with it); a monitor that survives a fault only counts what it received, and its fits,
    a worker's CPU-seconds per run, check nothing there."""
    envs = envs or {}
    fit = () if fitting else NO_FIT_ARGS
    monitor = procs.python(MONITOR, *fit, name="monitor", env=envs.get("monitor", ros_env))
    recorder = procs.python(RECORD, "-o", str(bag), name="record", env=envs.get("record", ros_env))
    sim = procs.python(SIM, "--scenario", "moscow_stable", "--ros-args", "-p", f"revolutions:={revolutions}",
                       "-p", f"samples_per_revolution:={SPR}", "-p", "wait_for_ackers:=2", *sim_args,
                       name="sim", env=envs.get("sim", ros_env))
    return sim, monitor, recorder


@pytest.mark.parametrize("signame", list(SIGNALS))
@pytest.mark.parametrize("victim", ["sim", "monitor", "record"])
def test_a_process_killed_at_a_random_moment(rclpy_node, procs, ros_env, tmp_path, rng, victim, signame):
    seed = rng.seed_value
    sig = SIGNALS[signame]
    status = Status(rclpy_node)
    bag = tmp_path / "bag"
    envs = {victim: short_lease_env(ros_env)} if sig == signal.SIGKILL else {}
    # paced, so that the run lasts long enough for a signal "in the middle" however loaded the
    # machine is (at rate 0 a quiet machine would finish in about a second)
    sim, monitor, recorder = _start_stack(procs, ros_env, bag, "-p", f"real_time_factor:={PACED_RTF}", envs=envs,
                                          fitting=victim == "monitor")
    dt_s = sample_period_s(scenario("moscow_stable", samples_per_revolution=SPR))
    total = REVS * SPR
    # under way (the monitor reports each revolution; the simulator starts only once both ack)
    wait_until(rclpy_node, lambda: status.monitored() > 0, 40, "the first samples at the monitor")
    # the random moment of the fault (not a synchronisation): the run lasts REVS * SPR / PACED_RATE = 6.4 s
    end = time.monotonic() + rng.uniform(0.0, 1.2)
    wait_until(rclpy_node, lambda: time.monotonic() > end, 10, "the random moment")
    target = {"sim": sim, "monitor": monitor, "record": recorder}[victim]
    others = [p for p in (sim, monitor, recorder) if p is not target]
    assert sim.poll() is None, f"the run ended before the fault (seed {seed}): make it longer"
    target.send_signal(sig)
    signalled = status.mark()
    code = procs.wait(target, 20)
    if sig == signal.SIGKILL:
        assert code == -signal.SIGKILL
    else:
        assert code == 0, f"{victim} exited {code} on {signame} (seed {seed}):\n{procs.log(target)[-3000:]}"
        _no_traceback(procs, target)

    if victim == "sim":
        # the survivors reported their final counts (the same in two reports after the signal)
        wait_until(rclpy_node, lambda: status.settled("gyro_monitor", "samples_used", signalled)
                   and status.settled("gyro_record", "/gyro/gimbal", signalled), 20,
                   f"the survivors' final counts (seed {seed})")
        assert monitor.poll() is None and recorder.poll() is None, "monitor or recorder died with the simulator"
        assert status.recorded() > 0
        monitored, recorded = status.monitored(), status.recorded()
    else:
        # the simulator goes on without the victim, finishes and drains to the survivor
        # (after SIGKILL once the victim's lease has expired: short_lease_env), and names the
        # victim short (exit EXIT_SHORT), unless the signal came after its last sample
        code = procs.wait(sim, 90)
        log = procs.log(sim)
        assert f"done: {total} samples" in log, log[-2000:]
        victim_name, survivor_name = (("/gyro_record", "/gyro_monitor") if victim == "record"
                                      else ("/gyro_monitor", "/gyro_record"))
        assert code in (0, EXIT_SHORT), log[-3000:]
        assert (code == EXIT_SHORT) == (f"{victim_name} is short by" in log), log[-3000:]
        assert f"{survivor_name} is short" not in log, log[-3000:]
        survivor = monitor if victim == "record" else recorder
        assert survivor.poll() is None
        if victim == "record":
            wait_until(rclpy_node, lambda: status.monitored() == total, 20, f"the monitor to have all {total} samples")
        else:
            wait_until(rclpy_node, lambda: status.recorded() == total, 20, f"the recorder to have all {total}")
        monitored, recorded = status.monitored(), status.recorded()

    for proc in others:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    for proc in others:
        if proc is not sim:  # the simulator's exit status was checked above
            assert procs.wait(proc, 20) == 0, f"{proc.log_name} (seed {seed}):\n{procs.log(proc)[-3000:]}"
        _no_traceback(procs, proc)

    if victim == "record" and sig == signal.SIGKILL:
        assert not (bag / "metadata.yaml").exists()
        _recover(bag, ros_env)
    n = check_bag(bag, dt_s, recovered=victim == "record" and sig == signal.SIGKILL,
                  spread=ACK_WINDOW if victim == "record" else 1)
    if victim == "record":
        assert n <= total and monitored == total
        if sig != signal.SIGKILL:
            assert f"  /gyro/gimbal  {n}" in procs.log(recorder, "out")
    elif victim == "monitor":
        assert n == recorded == total and 0 < monitored <= total
    else:
        # both held back the simulator; at most one ack window apart when it died
        assert n == recorded and abs(n - monitored) <= ACK_WINDOW and n > 0, (n, monitored)


def test_one_ctrl_c_to_all_three_loses_nothing(rclpy_node, procs, ros_env, tmp_path, rng):
    """SIGINT to the simulator, the monitor and the recorder at once (a terminal's Ctrl-C to their
    process group; ros2 launch forwards it the same way): the simulator stops publishing and drains,
    the monitor and the recorder wind down, taking what is still on its way, so the simulator finds
    nobody short (exit 0) and the bag holds every sample it published.  (The monitor once stopped at
    its signal: with samples still queued for it the simulator exited EXIT_SHORT.)"""
    seed = rng.seed_value
    status = Status(rclpy_node)
    bag = tmp_path / "bag"
    sim, monitor, recorder = _start_stack(procs, ros_env, bag, "-p", f"real_time_factor:={PACED_RTF}", fitting=True)
    wait_until(rclpy_node, lambda: status.monitored() > 0, 40, "the first samples at the monitor")
    end = time.monotonic() + rng.uniform(0.0, 1.2)  # the random moment (not a synchronisation)
    wait_until(rclpy_node, lambda: time.monotonic() > end, 10, "the random moment")
    assert sim.poll() is None, f"the run ended before the signal (seed {seed}): make it longer"
    for proc in (sim, monitor, recorder):
        proc.send_signal(signal.SIGINT)
    codes = {p.log_name: procs.wait(p, 30) for p in (sim, monitor, recorder)}
    assert codes == {"sim": 0, "monitor": 0, "record": 0}, (
        f"{codes} (seed {seed}); simulator:\n{procs.log(sim)[-2000:]}\nmonitor:\n{procs.log(monitor)[-1500:]}")
    for proc in (sim, monitor, recorder):
        _no_traceback(procs, proc)
    (done,) = re.findall(r"done: (\d+) samples", procs.log(sim))
    n = check_bag(bag, sample_period_s(scenario("moscow_stable", samples_per_revolution=SPR)))
    assert n == int(done) > 0, (n, done, seed)


@pytest.mark.parametrize("signame", list(SIGNALS))
def test_gyro_stack_signalled_at_a_random_moment(procs, ros_env, tmp_path, rng, signame):
    """The in-process main job: SIGINT/SIGTERM finish the bag and exit without a traceback;
    after SIGKILL the bag is recoverable."""
    seed = rng.seed_value
    sig = SIGNALS[signame]
    bag = tmp_path / "stack_bag"
    # many revolutions and a verdict that never settles: the run is under way when the signal
    # comes (rho0 = 120 deg alone still converged within 29 revolutions, so CI once signalled
    # a stack that was already exiting)
    stack = procs.python("gyro_sim.app.stack", "--scenario", "moscow_stable", "--revolutions", "400", "--no-plot",
                         "--quiet", "-o", str(bag), "--set", "rho0_deg=120", "--set", f"samples_per_revolution={SPR}",
                         "--set", "hold_revolutions=1000000", name="stack", env=ros_env)
    mcap = bag / f"{bag.name}_0.mcap"

    def wrote_a_chunk() -> bool:
        assert stack.poll() is None, procs.log(stack)[-3000:]
        return mcap.is_file() and mcap.stat().st_size > 20_000

    wait_until(None, wrote_a_chunk, 40, "gyro_stack's first chunk")
    time.sleep(rng.uniform(0.0, 1.0))  # the random moment of the signal (not a synchronisation)
    assert stack.poll() is None, f"gyro_stack ended before the signal (seed {seed})"
    stack.send_signal(sig)
    code = procs.wait(stack, 30)
    dt_s = sample_period_s(scenario("moscow_stable", samples_per_revolution=SPR))
    if sig == signal.SIGKILL:
        assert code == -signal.SIGKILL
        _recover(bag, ros_env)
        n = check_bag(bag, dt_s, recovered=True, spread=ACK_WINDOW)
    else:
        _no_traceback(procs, stack)
        # interrupted is not a failure of the run: 0, or the conventional 128 + signal
        assert code in (0, 128 + sig), f"gyro_stack exited {code} on {signame} (seed {seed}):\n{procs.log(stack)}"
        assert (bag / "metadata.yaml").is_file(), "the bag was not finished"
        n = check_bag(bag, dt_s, spread=ACK_WINDOW)
    assert n > 0


def test_simulator_restarted_mid_run_the_monitor_resets_and_converges_again(rclpy_node, procs, ros_env):
    """Run 1 is stopped half way; run 2 starts again at sample 1 (time jumps back by the whole run):
    the monitor counts one reset, starts afresh and converges to the exact cycle again
    (reference.MOSCOW_STABLE)."""
    from std_msgs.msg import Bool

    status = Status(rclpy_node)
    # keep every change (the latched topic's depth 1 would keep only the last)
    converged = Collector(rclpy_node, Bool, "/gyro/converged", keep_all_qos(latched=True)).messages
    monitor = procs.python(MONITOR, name="monitor", env=ros_env)
    # start on the cycle: convergence is a matter of hold_revolutions (3), not of the slow approach
    args = ["--scenario", "moscow_stable", "--ros-args", "-p", "rho0_deg:=38.35", "-p", "wait_for_ackers:=1",
            "-p", f"samples_per_revolution:={SPR}"]
    first = procs.python(SIM, *args, name="sim1", env=ros_env)
    wait_until(rclpy_node, lambda: converged and converged[-1].data is True and status.values("gyro_monitor"), 60,
               "convergence in the first run")
    before = int(status.values("gyro_monitor")["resets"])
    first.send_signal(signal.SIGINT)
    assert procs.wait(first, 20) == 0
    stopped = status.mark()
    wait_until(rclpy_node, lambda: status.settled("gyro_monitor", "samples_used", stopped), 20,
               "the monitor's count after the first run")
    used = status.monitored()  # the counters run on across resets
    second = procs.python(SIM, *args, "-p", "revolutions:=8", name="sim2", env=ros_env)
    wait_until(rclpy_node, lambda: second.poll() is not None, 60, "the second run to finish")
    assert second.returncode == 0, procs.log(second)
    wait_until(rclpy_node, lambda: status.monitored() == used + 8 * SPR, 20, "the second run's samples")
    values = status.values("gyro_monitor")
    assert int(values["resets"]) == before + 1
    assert "time jumped back" in values["last_reset"]
    assert values["state"] == "CONVERGED"
    assert abs(float(values["rho_mean_deg"]) - MOSCOW_STABLE.mean_rho_deg) <= 0.05
    # /gyro/converged (on change): true, false at the reset, true again
    assert [m.data for m in converged][-3:] == [True, False, True]
    assert monitor.poll() is None


@pytest.mark.parametrize("late", ["monitor", "record"])
def test_late_monitor_or_recorder_still_receives_the_configuration(rclpy_node, procs, ros_env, tmp_path, late):
    """The simulator runs (with the other acknowledger, so it is under way and paced) before the
    late node starts; the late node gets the latched /gyro/config all the same.
    equatorial_fig2_4 differs from the defaults (base equatorial, mc1 = -0.1)."""
    import yaml

    status = Status(rclpy_node)
    bag = tmp_path / "late"
    early = (procs.python(RECORD, "-o", str(bag), name="record", env=ros_env) if late == "monitor"
             else procs.python(MONITOR, name="monitor", env=ros_env))
    sim = procs.python(SIM, "--scenario", "equatorial_fig2_4", "--ros-args", "-p", "wait_for_ackers:=1",
                       "-p", f"samples_per_revolution:={SPR}", name="sim", env=ros_env)
    probe = status.recorded if late == "monitor" else status.monitored
    wait_until(rclpy_node, lambda: probe() > SPR, 40, "the run to be under way")
    if late == "monitor":
        monitor = procs.python(MONITOR, name="monitor", env=ros_env)
        wait_until(rclpy_node, lambda: status.monitored() > 0, 40, "the late monitor's first samples")
        wait_until(rclpy_node, lambda: "monitoring the esg model from /gyro/config" in procs.log(monitor), 10,
                   "the late monitor to configure from /gyro/config")
        v = status.values("gyro_monitor")
        assert "no /gyro/config" not in procs.log(monitor)
        # the equatorial base's cycle, not the defaults' polar one (38.181 deg first order)
        assert abs(float(v["first_order_rho_deg"]) - EQUATORIAL_FIG2_4.first_order_rho_deg) < 0.01, v
        sim.send_signal(signal.SIGINT)
        assert procs.wait(sim, 20) == 0
    else:
        recorder = procs.python(RECORD, "-o", str(bag), name="record", env=ros_env)
        wait_until(rclpy_node, lambda: status.recorded() > 0, 40, "the late recorder's first samples")
        sim.send_signal(signal.SIGINT)
        assert procs.wait(sim, 20) == 0
        recorder.send_signal(signal.SIGINT)
        assert procs.wait(recorder, 20) == 0
        with BagReader(bag) as r:
            configs = list(r.messages(["/gyro/config"]))
        from rclpy.serialization import deserialize_message
        from std_msgs.msg import String

        assert len(configs) == 1
        doc = yaml.safe_load(deserialize_message(configs[0].data, String).data)
        assert doc["gyro_sim"]["ros__parameters"]["base"] == "equatorial"
        assert doc["gyro_sim"]["ros__parameters"]["mc1"] == -0.1
    assert early.poll() is None, procs.log(early)[-3000:]


def _stale_shm_after_sigkill(procs, ros_env, rclpy_node) -> List[str]:
    """SIGKILL a real simulator while it sends to this process over shared memory; its files stay."""
    from sensor_msgs.msg import JointState

    from gyro_sim.ros.qos import DATA_QOS

    before = shm_files()
    got = Collector(rclpy_node, JointState, "/gyro/gimbal", DATA_QOS).messages
    sim = procs.python(SIM, "--ros-args", "-p", "real_time_factor:=1e6", name="doomed", env=ros_env)
    wait_until(rclpy_node, lambda: len(got) > 20, 40, "samples from the doomed simulator")
    sim.kill()
    sim.wait(10)
    left = sorted(shm_files() - before)
    return left


def _locked(name: str) -> bool:
    import fcntl

    with open(Path("/dev/shm") / name, "rb") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return True
        fcntl.flock(fh, fcntl.LOCK_UN)
        return False


def test_stale_shared_memory_from_a_crash_does_not_break_a_new_run(rclpy_node, procs, ros_env, tmp_path):
    """Fast DDS keeps its segments in /dev/shm (fastrtps_*); a SIGKILLed participant leaves them,
    with their lock files free.  A whole new stack on top of them loses nothing."""
    stale = _stale_shm_after_sigkill(procs, ros_env, rclpy_node)
    try:
        stale_locks = [n for n in stale if n.endswith("_el") and not _locked(n)]
        assert stale_locks, f"the killed simulator left no stale Fast DDS segment: {stale}"
        bag = tmp_path / "after_crash"
        status = Status(rclpy_node)
        sim, monitor, recorder = _start_stack(procs, ros_env, bag, revolutions=10)
        assert procs.wait(sim, 90) == 0, procs.log(sim)[-3000:]
        total = 10 * SPR
        try:
            wait_until(rclpy_node, lambda: status.monitored() == total and status.recorded() == total, 20,
                       f"all {total} samples at the monitor and the recorder")
        except AssertionError as exc:
            raise AssertionError(f"{exc}: monitored {status.monitored()}, recorded {status.recorded()}, "
                                 f"{len(status.arrays)} diagnostics; monitor:\n{procs.log(monitor)[-1500:]}"
                                 f"\nrecorder:\n{procs.log(recorder)[-1500:]}") from None
        for proc in (monitor, recorder):
            proc.send_signal(signal.SIGINT)
            assert procs.wait(proc, 20) == 0
        for proc in (sim, monitor, recorder):
            for stream in ("err", "out"):
                assert "open_and_lock_file failed" not in procs.log(proc, stream)
                assert "RTPS_TRANSPORT_SHM" not in procs.log(proc, stream), procs.log(proc, stream)[-2000:]
        assert check_bag(bag, sample_period_s(scenario("moscow_stable", samples_per_revolution=SPR))) == total
    finally:
        # only what this session's processes held and nobody holds any more
        LEDGER.remove_stale()
