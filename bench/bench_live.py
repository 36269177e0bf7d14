#!/usr/bin/env python3
"""Live throughput: the stack against the best rclpy does on this machine, in one run.

    .venv/bin/python bench/bench_live.py [--quick] [--json] [--revolutions N] [--trial-s S]

1. **Bare ceiling.**  This process publishes sensor_msgs/JointState (two
   joints, as the simulator does) on one topic, reliable keep-all; a separate
   subscriber process (rclpy SingleThreadedExecutor, reliable keep-all)
   counts what it *receives* and reports its counts back.  The publish rate is
   stepped (500, 1000, 2000, ... msg/s; then bisected between the last
   sustained and the first unsustained step).  A rate is sustained (lossless)
   when, for a trial of ``--trial-s`` seconds, the publisher kept the rate
   (within 5 %), the subscriber received every message, and its last message
   arrived within ``LAG_S + LAG_FRACTION * trial`` of the last publish: it
   kept up.  Above that rate the backlog grows without bound; keep-all hides
   it for a while, a keep-last queue (the stack's DATA_QOS, depth 1000) loses
   samples as soon as the backlog passes its depth.  The ceiling is the
   highest sustained rate.  The same pair is then stepped again with a
   subscriber that, after each message, takes what is already queued
   (gyro_sim.ros.flow.subscribe_draining, as the stack's monitor and recorder
   do): the ceiling of the stack's own way of taking.
2. **The stack in separate processes**: gyro_sim (real_time_factor 0, as fast
   as the acknowledgements allow) -> gyro_monitor + gyro_record, moscow_stable
   at 360 samples per revolution.  Counted at the receiving end: the bag's
   per-topic counts and receive (log) times, and the monitor's count of the
   samples it processed (one /gyro/cone_angle each; from its /diagnostics).
3. **The in-process main job** (gyro_stack: the three nodes in one executor,
   handing each other their messages directly, gyro_sim.ros.local, while every
   topic also goes out over DDS), same scenario, run for the full
   revolutions (the monitor's hold_revolutions is raised so that the
   verdict does not end it early).

Messages per second of the stack = 3 x samples per second: each sample is
/clock + /gyro/gimbal + /gyro/spin_axis, all three received and written by
the recorder (which also receives the monitor's /gyro/cone_angle: 4 messages
per sample into the busiest process; with the monitor's /gyro/gimbal and
/clock, 6 subscription deliveries per sample, each one executor callback, in
separate processes; none in gyro_stack).
The rate is taken between the first
and the last /gyro/gimbal receive time in the bag (start-up excluded).  CPU
per process over the same window says what limits the rate.

Target (issue): the stack holds at least 80 % of the bare ceiling with zero
loss, and the default settings stay below the rate where loss begins.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Dict, List, Optional, Tuple

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "test"))

import support  # noqa: E402  (test/support.py: claimed ROS domains, the test suite's isolation)

BARE_TOPIC = "/bench/bare"
REPORT_TOPIC = "/bench/report"
LADDER = (500, 1000, 2000, 4000, 8000, 16000, 32000, 64000)
BISECTIONS = 3
#: the subscriber's last message may arrive at most LAG_S + LAG_FRACTION * trial after the last publish
#: (scheduling noise on a shared machine; a subscriber that cannot keep up falls behind linearly)
LAG_S = 0.05
LAG_FRACTION = 0.02
TARGET = 0.8


def _cpu_s(pid: int) -> Optional[float]:
    """User + system CPU seconds of a live process (None once it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


# -- the bare pair ---------------------------------------------------------------------------------

def subscriber_main(draining: bool = False) -> None:
    """The bare subscriber: counts per trial (frame_id), reports every 0.1 s.  ``draining``: it
    takes what is queued after each message, as the stack's monitor and recorder do
    (gyro_sim.ros.flow.subscribe_draining), instead of one message per executor wait."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    rclpy.init()
    node = rclpy.create_node("bench_bare_subscriber")
    counts: Dict[str, List[int]] = {}

    def on_msg(msg: JointState) -> None:
        now = time.time_ns()
        c = counts.get(msg.header.frame_id)
        if c is None:
            counts[msg.header.frame_id] = [1, now, now]
        else:
            c[0] += 1
            c[2] = now

    if draining:
        from gyro_sim.ros.flow import subscribe_draining

        subscribe_draining(node, JointState, BARE_TOPIC, lambda msg, _info: on_msg(msg), support.keep_all_qos())
    else:
        node.create_subscription(JointState, BARE_TOPIC, on_msg, support.keep_all_qos())
    report = node.create_publisher(String, REPORT_TOPIC, 10)
    node.create_timer(0.1, lambda: report.publish(String(data=json.dumps(counts))))
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


class BarePair:
    def __init__(self, node, tmp: Path, draining: bool = False):
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String

        self.node = node
        role = "draining-subscriber" if draining else "subscriber"
        self.proc = subprocess.Popen([sys.executable, __file__, "--role", role], cwd=str(REPO),
                                     stdout=open(tmp / f"bare_{role}.out", "w"), stderr=subprocess.STDOUT)
        self.pub = node.create_publisher(JointState, BARE_TOPIC, support.keep_all_qos())
        self.report: Dict[str, List[int]] = {}
        node.create_subscription(String, REPORT_TOPIC, lambda m: setattr(self, "report", json.loads(m.data)), 10)
        self.msg = JointState(name=["alpha1", "alpha2"], position=[0.5, 0.25], velocity=[1e-5, -2e-5])
        self.trials = 0
        self._spin_until(lambda: self.pub.get_subscription_count() > 0 and self.report is not None
                         and self.proc.poll() is None, 30, "the bare subscriber")
        self.trial(500, 0.5)  # warm-up: discovery and first allocations out of the way

    def _spin_until(self, predicate, timeout: float, what: str) -> None:
        import rclpy

        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise RuntimeError(f"timed out waiting for {what}")
            rclpy.spin_once(self.node, timeout_sec=0.02)

    def trial(self, rate: float, seconds: float) -> Dict:
        from gyro_sim.stamps import to_time

        self.trials += 1
        tid = f"trial{self.trials}"
        n = max(1, int(rate * seconds))
        msg, publish = self.msg, self.pub.publish
        msg.header.frame_id = tid
        t0 = time.perf_counter()
        sent = 0
        while sent < n:
            due = min(n, int((time.perf_counter() - t0) * rate) + 1)
            while sent < due:
                sent += 1
                to_time(sent, msg.header.stamp)
                publish(msg)
            ahead = sent / rate - (time.perf_counter() - t0)
            if ahead > 0.0005:
                time.sleep(ahead)
        pub_s = time.perf_counter() - t0
        last_pub_ns = time.time_ns()
        try:
            self._spin_until(lambda: self.report.get(tid, [0])[0] >= n, max(2.0, 0.5 * seconds), tid)
        except RuntimeError:
            pass
        received, _first_ns, last_ns = self.report.get(tid, [0, 0, 0])
        lag_s = (last_ns - last_pub_ns) / 1e9 if received else float("inf")
        kept_rate = pub_s <= seconds * 1.05 + 0.01
        ok = received == n and kept_rate and lag_s <= LAG_S + LAG_FRACTION * seconds
        return {"rate": rate, "sent": n, "received": received, "lag_s": lag_s, "publish_s": pub_s,
                "kept_rate": kept_rate, "ok": ok}

    def close(self) -> None:
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def bare_ceiling(node, tmp: Path, trial_s: float, log, draining: bool = False) -> Tuple[float, float, List[Dict]]:
    """(highest sustained rate, lowest unsustained rate tried), trials."""
    pair = BarePair(node, tmp, draining)
    name = "bare, draining" if draining else "bare"
    trials: List[Dict] = []
    try:
        lo, hi = 0.0, None
        for rate in LADDER:
            t = pair.trial(rate, trial_s)
            trials.append(t)
            log(f"{name} {rate:>8.0f} msg/s: received {t['received']}/{t['sent']}, lag {t['lag_s']:.3f} s, "
                f"{'sustained' if t['ok'] else 'NOT sustained'}")
            if not t["ok"]:
                hi = rate
                break
            lo = rate
        if hi is None:
            hi = float("inf")
        else:
            for _ in range(BISECTIONS):
                mid = round((lo + hi) / 2, -1)
                t = pair.trial(mid, trial_s)
                trials.append(t)
                log(f"{name} {mid:>8.0f} msg/s: received {t['received']}/{t['sent']}, lag {t['lag_s']:.3f} s, "
                    f"{'sustained' if t['ok'] else 'NOT sustained'}")
                if t["ok"]:
                    lo = mid
                else:
                    hi = mid
    finally:
        pair.close()
    return lo, hi, trials


# -- the stack -----------------------------------------------------------------------------------

def _params_file(tmp: Path, spr: int) -> Path:
    return support.write_unsettled_params(tmp / "bench_live.yaml", spr)


def _bag_rate(bag: Path) -> Tuple[Dict[str, int], float, float]:
    """Per-topic counts, samples per second between the first and last /gyro/gimbal receive time."""
    from gyro_sim.recording import BagReader

    with BagReader(bag) as r:
        counts = dict(r.counts)
        times = [m.log_time_ns for m in r.messages(["/gyro/gimbal"])]
    span_s = (times[-1] - times[0]) / 1e9
    return counts, (len(times) - 1) / span_s, span_s


def stack_processes(node, tmp: Path, revolutions: int, spr: int, log) -> Dict:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    bag = tmp / "processes"
    params = _params_file(tmp, spr)
    # The monitor's own count of processed samples (one cone angle published each), from its
    # diagnostics: a few messages a second.  Counting /gyro/cone_angle here instead would make
    # this process a non-acknowledging subscriber of a keep-last stream, which drops when it lags.
    cone: List[int] = [0]

    def on_diag(msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == "gyro_monitor":
                used = {kv.key: kv.value for kv in status.values}.get("samples_used")
                if used is not None:
                    cone[0] = max(cone[0], int(used))

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, support.keep_all_qos())
    py = [sys.executable, "-m"]
    logs = {name: open(tmp / f"{name}.err", "w") for name in ("monitor", "record", "sim")}
    monitor = subprocess.Popen([*py, "gyro_sim.app.monitor", "--ros-args", "--params-file", str(params)], cwd=str(REPO),
                               stdout=subprocess.DEVNULL, stderr=logs["monitor"])
    recorder = subprocess.Popen([*py, "gyro_sim.ros.record_node", "-o", str(bag)], cwd=str(REPO),
                                stdout=subprocess.DEVNULL, stderr=logs["record"])
    sim = subprocess.Popen([*py, "gyro_sim.ros.sim_node", "--ros-args", "--params-file", str(params),
                            "-p", f"revolutions:={revolutions}", "-p", "wait_for_ackers:=2"], cwd=str(REPO),
                           stdout=subprocess.DEVNULL, stderr=logs["sim"])
    n = revolutions * spr
    try:
        deadline = time.monotonic() + 60
        while cone[0] == 0:
            if time.monotonic() > deadline or sim.poll() is not None:
                raise RuntimeError("the separate-process stack did not start: see " + str(tmp))
            rclpy.spin_once(node, timeout_sec=0.01)
        cpu0 = {p.pid: _cpu_s(p.pid) or 0.0 for p in (sim, monitor, recorder)}
        cpu1: Dict[int, float] = {}
        while sim.poll() is None:
            for p in (sim, monitor, recorder):
                c = _cpu_s(p.pid)
                if c is not None and p.poll() is None:
                    cpu1[p.pid] = c
            rclpy.spin_once(node, timeout_sec=0.05)
        for p in (monitor, recorder):
            cpu1[p.pid] = _cpu_s(p.pid) or cpu1.get(p.pid, 0.0)
        end = time.monotonic() + 10
        while cone[0] < n and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
    finally:
        for p in (monitor, recorder, sim):
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in (monitor, recorder, sim):
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                p.kill()
    counts, rate, span_s = _bag_rate(bag)
    cpu = {name: (cpu1.get(p.pid, 0.0) - cpu0[p.pid]) / span_s
           for name, p in (("sim", sim), ("monitor", monitor), ("record", recorder))}
    log(f"processes: {counts.get('/gyro/gimbal')} samples in {span_s:.2f} s = {rate:.0f} samples/s; "
        f"cone angles {cone[0]}; CPU " + ", ".join(f"{k} {v:.0%}" for k, v in cpu.items()))
    short = {t: n - counts.get(t, 0) for t in ("/clock", "/gyro/gimbal", "/gyro/spin_axis")}
    short["monitor (cone angles published)"] = n - cone[0]
    lost = sum(short.values())
    where = ", ".join(f"{t} {k}" for t, k in short.items() if k)
    return {"samples": n, "rate": rate, "lost": lost, "counts": counts, "cone": cone[0], "cpu": cpu,
            "note": f"CPU over the run: sim {cpu['sim']:.0%}, monitor {cpu['monitor']:.0%}, "
                    f"recorder {cpu['record']:.0%} of a core" + (f"; missing: {where}" if where else "")}


def stack_in_process(tmp: Path, revolutions: int, spr: int, log) -> Dict:
    bag = tmp / "in_process"
    params = _params_file(tmp, spr)
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "gyro_sim.app.stack", "--params", str(params), "--revolutions",
                             str(revolutions), "-o", str(bag), "--no-plot", "--quiet", "--json"], cwd=str(REPO),
                            stdout=subprocess.PIPE, stderr=open(tmp / "stack.err", "w"), text=True)
    out = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise RuntimeError(f"gyro_stack exited {proc.returncode}: see {tmp / 'stack.err'}")
    result = json.loads(out)
    counts, rate, span_s = _bag_rate(bag)
    n = revolutions * spr
    cpu = (usage.ru_utime + usage.ru_stime) / (time.monotonic() - t0)
    log(f"gyro_stack: {counts.get('/gyro/gimbal')} samples in {span_s:.2f} s = {rate:.0f} samples/s; "
        f"published/monitored/recorded {result['samples_published']}/{result['samples_monitored']}/"
        f"{result['samples_recorded']}")
    short = {t: n - counts.get(t, 0) for t in ("/clock", "/gyro/gimbal", "/gyro/spin_axis", "/gyro/cone_angle")}
    short["monitor"] = n - int(result["samples_monitored"])
    lost = sum(short.values())
    where = ", ".join(f"{t} {k}" for t, k in short.items() if k)
    return {"samples": n, "rate": rate, "lost": lost, "counts": counts, "cpu": cpu,
            "note": f"one process, one executor; CPU {cpu:.0%} of a core over the whole run"
                    + (f"; missing: {where}" if where else "")}


# -- report --------------------------------------------------------------------------------------

def run(args) -> List[Dict]:
    import rclpy

    domain = support.claim_domain()
    os.environ.update(support.ros_env(domain))
    log = (lambda s: print(s, file=sys.stderr, flush=True)) if not args.json else (lambda s: None)
    log(f"ROS_DOMAIN_ID {domain} (claimed), localhost discovery, {os.cpu_count()} cores")
    rows: List[Dict] = []
    with tempfile.TemporaryDirectory(prefix="bench_live_") as d:
        tmp = Path(d)
        rclpy.init()
        node = rclpy.create_node("bench_live")
        try:
            ceiling, lossy, trials = bare_ceiling(node, tmp, args.trial_s, log)
            drained, drained_lossy, _ = bare_ceiling(node, tmp, args.trial_s, log, draining=True)
            procs = stack_processes(node, tmp, args.revolutions, args.spr, log)
        finally:
            node.destroy_node()
            rclpy.try_shutdown()
        inproc = stack_in_process(tmp, args.revolutions, args.spr, log)

    def row(case, value, unit, note=""):
        rows.append({"benchmark": "live", "case": case, "value": value, "unit": unit, "note": note})

    row("bare pair: highest sustained rate (ceiling)", ceiling, "msg/s",
        f"JointState, reliable keep-all, separate-process SingleThreadedExecutor subscriber; {args.trial_s:g} s trials")
    row("bare pair: lowest unsustained rate tried", lossy, "msg/s",
        "the subscriber falls behind: loss begins between the two (at once with a depth-limited queue)")
    row("bare pair, draining subscriber: highest sustained rate", drained, "msg/s",
        f"the same pair, its subscriber taking what is queued after each message as the stack's do; "
        f"lowest unsustained rate tried {drained_lossy:,.0f} msg/s")
    for name, r in (("stack, separate processes", procs), ("gyro_stack, one process", inproc)):
        msgs = 3 * r["rate"]
        row(f"{name}: samples", r["rate"], "samples/s",
            f"{r['samples']} samples ({args.revolutions} rev x {args.spr}), lost {r['lost']}")
        row(f"{name}: messages (3 per sample)", msgs, "msg/s",
            f"{msgs / ceiling:.0%} of the bare ceiling (target {TARGET:.0%}), {msgs / drained:.0%} of the draining "
            f"pair's; {r['note']}")
        row(f"{name}: messages lost", r["lost"], "msg", "bag counts and monitor cone angles vs published"
            + (f" ({r['note'].split('missing: ')[1]})" if "missing: " in r["note"] else ""))
    row("stack, separate processes: subscription deliveries (6 per sample)", 6 * procs["rate"], "msg/s",
        f"{6 * procs['rate'] / ceiling:.0%} of the bare ceiling: the recorder takes /clock, /gyro/gimbal, "
        "/gyro/spin_axis, /gyro/cone_angle, the monitor /gyro/gimbal and /clock (sim time); in gyro_stack "
        "they take none (gyro_sim.ros.local)")
    below = 3 * procs["rate"] < drained_lossy
    row("default settings below the loss onset", 1.0 if below else 0.0, "yes=1",
        f"separate processes {3 * procs['rate']:.0f} msg/s vs loss from {drained_lossy:.0f} msg/s for a "
        "subscriber that takes as the stack's do, without flow control: real_time_factor 0 is paced by "
        "acknowledgements, so it never outruns the subscribers that acknowledge; gyro_stack's own monitor "
        "and recorder take each sample in the call that publishes it (no queue; its lost row counts them)")
    return rows


def format_rows(rows: List[Dict]) -> str:
    width = max(len(r["case"]) for r in rows)
    out = [f"{'live throughput':<{width}}  {'value':>10}  {'unit':<9}  note"]
    for r in rows:
        v = r["value"]
        text = f"{v:10,.0f}" if isinstance(v, (int, float)) and abs(v) >= 10 else f"{v:10.3g}"
        out.append(f"{r['case']:<{width}}  {text}  {r['unit']:<9}  {r['note']}")
    return "\n".join(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--role", choices=("driver", "subscriber", "draining-subscriber"), default="driver",
                        help=argparse.SUPPRESS)
    parser.add_argument("--quick", action="store_true", help="shorter trials and runs (for bench/run_all.py)")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    parser.add_argument("--revolutions", type=int, default=None, help="stack runs: revolutions (default 20, quick 8)")
    parser.add_argument("--spr", type=int, default=360, help="stack runs: samples per revolution (default 360)")
    parser.add_argument("--trial-s", type=float, default=None, help="bare trials: seconds each (default 2, quick 1)")
    args = parser.parse_args()
    if args.role != "driver":
        subscriber_main(draining=args.role == "draining-subscriber")
        return
    args.revolutions = args.revolutions or (8 if args.quick else 20)
    args.trial_s = args.trial_s or (1.0 if args.quick else 2.0)
    rows = run(args)
    print(json.dumps(rows, indent=1) if args.json else format_rows(rows))


if __name__ == "__main__":
    main()
