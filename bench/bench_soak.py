#!/usr/bin/env python3
"""Soak: a long run in separate processes under CPU load, counted at the receivers.

    .venv/bin/python bench/bench_soak.py [--revolutions 10000] [--spr 8] [--hogs 2] [--json]

gyro_sim (real_time_factor 0: as fast as the acknowledgements allow) -> gyro_monitor +
gyro_record, moscow_stable at ``--spr`` samples per revolution (8: 10,000 revolutions are
80,000 samples, a few minutes), while ``--hogs`` busy-loop processes compete for the cores
(started by this script and killed by it when the run ends, whatever happens).

Counted at the receiving end: the bag's per-topic counts and the monitor's own counters
(``samples_received``, ``samples_used``, ``gaps``, ``missing_samples`` from its
``/diagnostics``); the simulator's exit status and its short-acknowledger report.  Memory:
the resident set (VmRSS) of each of the three processes, sampled every ``--rss-period-s``;
"flat" is judged on the growth from the first quarter of the run to the last (means), so
that start-up allocation does not count.  A benchmark that prints a table, not a test.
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
from typing import Dict, List, Optional

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "test"))

import support  # noqa: E402  (test/support.py: claimed ROS domains, the test suite's isolation)
from hogs import start_hogs, stop_hogs  # noqa: E402

PER_SAMPLE = ("/clock", "/gyro/gimbal", "/gyro/spin_axis")
#: the CPU hogs end by themselves after this long, whatever happens to this script, s
HOG_LIMIT_S = 1800


def _rss_kib(pid: int) -> Optional[int]:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def _quarters(values: List[int]) -> Dict[str, float]:
    """Start (first sample), mean of the first and of the last quarter, peak, in MiB."""
    q = max(1, len(values) // 4)
    return {"start": values[0] / 1024, "first_quarter": sum(values[:q]) / q / 1024,
            "last_quarter": sum(values[-q:]) / q / 1024, "peak": max(values) / 1024}


def soak(revolutions: int, spr: int, hogs: int, rss_period_s: float, log) -> Dict:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    from gyro_sim.recording import BagReader

    domain = support.claim_domain()
    os.environ.update(support.ros_env(domain))
    log(f"ROS_DOMAIN_ID {domain} (claimed), {os.cpu_count()} cores, {hogs} CPU hogs")
    n = revolutions * spr
    monitor_values: Dict[str, int] = {}
    with tempfile.TemporaryDirectory(prefix="bench_soak_") as d:
        tmp = Path(d)
        params = support.write_unsettled_params(tmp / "soak.yaml", spr)
        bag = tmp / "soak_bag"
        rclpy.init()
        node = rclpy.create_node("bench_soak")

        def on_diag(msg: DiagnosticArray) -> None:
            for status in msg.status:
                if status.name == "gyro_monitor":
                    values = {kv.key: kv.value for kv in status.values}
                    for k in ("samples_received", "samples_used", "gaps", "missing_samples"):
                        if k in values:
                            monitor_values[k] = int(values[k])
                    monitor_values["level"] = status.level[0] if isinstance(status.level, bytes) else status.level

        node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, support.keep_all_qos())
        # bounded even if this script dies: timeout ends them after HOG_LIMIT_S (SIGTERM reaches them
        # through timeout, which forwards it)
        hog_procs = start_hogs(hogs, HOG_LIMIT_S)
        py = [sys.executable, "-m"]
        errs = {name: open(tmp / f"{name}.err", "w") for name in ("monitor", "record", "sim")}
        procs: Dict[str, subprocess.Popen] = {}
        rss: Dict[str, List[int]] = {"sim": [], "monitor": [], "record": []}
        t0 = time.monotonic()
        try:
            procs["monitor"] = subprocess.Popen([*py, "gyro_sim.app.monitor", "--ros-args", "--params-file",
                                                 str(params)], cwd=str(REPO), stdout=subprocess.DEVNULL,
                                                stderr=errs["monitor"])
            procs["record"] = subprocess.Popen([*py, "gyro_sim.ros.record_node", "-o", str(bag)], cwd=str(REPO),
                                               stdout=subprocess.DEVNULL, stderr=errs["record"])
            procs["sim"] = subprocess.Popen([*py, "gyro_sim.ros.sim_node", "--ros-args", "--params-file",
                                             str(params), "-p", f"revolutions:={revolutions}", "-p",
                                             "wait_for_ackers:=2"], cwd=str(REPO), stdout=subprocess.DEVNULL,
                                            stderr=errs["sim"])
            next_rss = 0.0
            while procs["sim"].poll() is None:
                now = time.monotonic()
                if now >= next_rss and monitor_values.get("samples_received", 0) > 0:
                    for name, p in procs.items():
                        kib = _rss_kib(p.pid)
                        if kib is not None:
                            rss[name].append(kib)
                    next_rss = now + rss_period_s
                rclpy.spin_once(node, timeout_sec=0.05)
            wall_s = time.monotonic() - t0
            end = time.monotonic() + 30  # the monitor's last diagnostics (every second)
            while monitor_values.get("samples_used", 0) < n and time.monotonic() < end:
                rclpy.spin_once(node, timeout_sec=0.05)
        finally:
            stop_hogs(hog_procs)
            for name in ("monitor", "record", "sim"):
                p = procs.get(name)
                if p is not None and p.poll() is None:
                    p.send_signal(signal.SIGINT)
            for p in procs.values():
                try:
                    p.wait(30)
                except subprocess.TimeoutExpired:
                    p.kill()
            node.destroy_node()
            rclpy.try_shutdown()
        sim_code = procs["sim"].returncode
        sim_err = (tmp / "sim.err").read_text()
        with BagReader(bag) as r:
            counts = dict(r.counts)
    short = [line for line in sim_err.splitlines() if "is short by" in line or "dropping" in line]
    return {"revolutions": revolutions, "spr": spr, "samples": n, "hogs": hogs, "wall_s": wall_s,
            "bag": {t: counts.get(t, 0) for t in PER_SAMPLE}, "monitor": monitor_values,
            "sim_exit": sim_code, "sim_reports": short, "rss": {k: _quarters(v) for k, v in rss.items() if v},
            "rss_samples": {k: len(v) for k, v in rss.items()}}


def table(r: Dict) -> str:
    n = r["samples"]
    m = r["monitor"]
    rows = [("run", f"{r['revolutions']:,} revolutions x {r['spr']} samples = {n:,} samples, {r['hogs']} CPU hogs, "
                    f"{r['wall_s']:.0f} s wall ({n / r['wall_s']:,.0f} samples/s)"),
            ("simulator exit status", f"{r['sim_exit']}" + (f"; {'; '.join(r['sim_reports'])}" if r["sim_reports"]
                                                              else " (no acknowledger short or dropped)"))]
    for t, k in r["bag"].items():
        rows.append((f"bag {t}", f"{k:,} (lost {n - k:,})"))
    used = m.get("samples_used", 0)
    rows.append(("monitor samples_received / samples_used",
                 f"{m.get('samples_received', 0):,} / {used:,} (lost {n - used:,})"))
    rows.append(("monitor gaps / missing_samples / level", f"{m.get('gaps')} / {m.get('missing_samples')} / "
                                                           f"{m.get('level')}"))
    for name, q in r["rss"].items():
        rows.append((f"RSS {name} (MiB)", f"start {q['start']:.1f}, first quarter {q['first_quarter']:.1f}, "
                                          f"last quarter {q['last_quarter']:.1f} "
                                          f"({q['last_quarter'] - q['first_quarter']:+.1f}), peak {q['peak']:.1f} "
                                          f"[{r['rss_samples'][name]} samples]"))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def _exit_on_sigterm(signum, frame) -> None:
    raise SystemExit(128 + signum)  # through soak()'s finally: hogs and nodes are stopped


def main() -> None:
    signal.signal(signal.SIGTERM, _exit_on_sigterm)
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--revolutions", type=int, default=10_000)
    p.add_argument("--spr", type=int, default=8, help="samples per revolution (default 8)")
    p.add_argument("--hogs", type=int, default=2, help="busy-loop processes during the run (default 2)")
    p.add_argument("--rss-period-s", type=float, default=2.0)
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    r = soak(args.revolutions, args.spr, args.hogs, args.rss_period_s,
             (lambda s: None) if args.json else (lambda s: print(s, file=sys.stderr, flush=True)))
    print(json.dumps(r, indent=2) if args.json else table(r))
    lost = sum(r["samples"] - k for k in r["bag"].values()) + r["samples"] - r["monitor"].get("samples_used", 0)
    raise SystemExit(0 if lost == 0 and r["sim_exit"] == 0 else 1)


if __name__ == "__main__":
    main()
