#!/usr/bin/env python3
"""Scale: peak memory and time per revolution of the headless main job over run length.

    .venv/bin/python bench/bench_scale.py [--revolutions 100 1000 10000] [--spr 8] [--json]

Each run is ``gyro_stack`` (simulator + monitor + recorder in one process,
recording a bag, no figure, no progress output) for moscow_stable, for the
full number of revolutions (the monitor's hold_revolutions is raised so that
the verdict does not end the run early), in its own process on a claimed ROS
domain.  Measured per run: peak RSS (``ru_maxrss`` of that child, from
``wait4``), wall time, the marginal time per revolution between runs, the bag's
size, and the RSS sampled every 0.5 s in the longest run: its slope over the
second half of that run is the memory growth per 1000 revolutions.

Samples per revolution default to 8, so that 10,000 revolutions take about two
minutes here; the integration work per revolution hardly depends on it
(steps sized by the dynamics, samples by dense output), the per-sample DDS
and recording work does
(``--spr 360`` for the scenario's own sampling: 45x the samples).

What may grow with run length: the bag's own buffers (the writer keeps one
chunk index per closed chunk for the summary, ~100 bytes each, and the open
chunk itself, at most 1 MiB) and the estimator's history of revolutions
(bounded at 1000 entries).  Anything beyond is a leak.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Dict, List

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "test"))

import support  # noqa: E402  (test/support.py: claimed ROS domains)


def _params(tmp: Path, spr: int) -> Path:
    return support.write_unsettled_params(tmp / "scale.yaml", spr)


def _rss_kib(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def run_one(tmp: Path, revolutions: int, spr: int) -> Dict:
    bag = tmp / f"run_{revolutions}"
    cmd = [sys.executable, "-m", "gyro_sim.app.stack", "--params", str(_params(tmp, spr)), "--revolutions",
           str(revolutions), "-o", str(bag), "--no-plot", "--quiet", "--json"]
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, cwd=str(REPO), stdout=subprocess.PIPE, stderr=open(tmp / f"{revolutions}.err", "w"),
                            text=True)
    trace: List[tuple] = []
    done = threading.Event()

    def sample() -> None:
        while not done.wait(0.5):
            trace.append((time.monotonic() - t0, _rss_kib(proc.pid)))

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    out = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    done.set()
    wall = time.monotonic() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise RuntimeError(f"gyro_stack exited {proc.returncode}; see {tmp / f'{revolutions}.err'}")
    result = json.loads(out)
    if result["samples_published"] != revolutions * spr:
        raise RuntimeError(f"the run ended early: {result['verdict']} after {result['samples_published']} samples")
    bag_bytes = sum(p.stat().st_size for p in bag.iterdir())
    return {"revolutions": revolutions, "wall_s": wall, "stack_s": result["wall_s"], "peak_rss_kib": usage.ru_maxrss,
            "bag_bytes": bag_bytes, "trace": [t for t in trace if t[1]],
            "lost": result["samples_published"] - min(result["samples_recorded"], result["samples_monitored"])}


def _slope_kib_per_s(trace: List[tuple]) -> float:
    """Least-squares RSS slope over the second half of a run."""
    half = [p for p in trace if p[0] >= trace[-1][0] / 2] if trace else []
    if len(half) < 3:
        return float("nan")
    n = len(half)
    mt = sum(t for t, _ in half) / n
    mr = sum(r for _, r in half) / n
    den = sum((t - mt) ** 2 for t, _ in half)
    return sum((t - mt) * (r - mr) for t, r in half) / den if den else float("nan")


def run(args) -> List[Dict]:
    os.environ.update(support.ros_env(support.claim_domain()))
    runs = []
    with tempfile.TemporaryDirectory(prefix="bench_scale_") as d:
        for revs in sorted(args.revolutions):
            r = run_one(Path(d), revs, args.spr)
            if not args.json:
                print(f"{revs} revolutions: {r['stack_s']:.1f} s, peak RSS {r['peak_rss_kib'] / 1024:.1f} MiB",
                      file=sys.stderr, flush=True)
            runs.append(r)
    rows: List[Dict] = []

    def row(case, value, unit, note=""):
        rows.append({"benchmark": "scale", "case": case, "value": value, "unit": unit, "note": note})

    for r in runs:
        n = r["revolutions"]
        row(f"{n} rev: peak RSS", r["peak_rss_kib"] / 1024, "MiB", f"bag {r['bag_bytes'] / 1024:.0f} KiB, "
            f"{n * args.spr} samples, lost {r['lost']}")
        row(f"{n} rev: time per revolution", 1e3 * r["stack_s"] / n, "ms", f"run {r['stack_s']:.1f} s "
            "(rclpy.init to drained; process start excluded)")
    if len(runs) >= 2:
        a, b = runs[-2], runs[-1]
        marginal = (b["stack_s"] - a["stack_s"]) / (b["revolutions"] - a["revolutions"])
        row(f"marginal time per revolution ({a['revolutions']} -> {b['revolutions']})", 1e3 * marginal, "ms",
            f"{args.spr} samples per revolution")
        grow = (b["peak_rss_kib"] - runs[0]["peak_rss_kib"]) / 1024
        row(f"peak RSS growth {runs[0]['revolutions']} -> {b['revolutions']} rev", grow, "MiB",
            f"bag grew {(b['bag_bytes'] - runs[0]['bag_bytes']) / 1024:.0f} KiB (on disk; its in-memory part "
            "is the open chunk and ~100 B per closed chunk)")
    last = runs[-1]
    slope = _slope_kib_per_s(last["trace"])
    per_1000 = slope * (last["stack_s"] / last["revolutions"]) * 1000 / 1024
    row(f"RSS slope, second half of the {last['revolutions']} rev run", per_1000, "MiB/1000 rev",
        f"{len(last['trace'])} samples of VmRSS every 0.5 s")
    return rows


def format_rows(rows: List[Dict]) -> str:
    width = max(len(r["case"]) for r in rows)
    out = [f"{'scale (headless gyro_stack)':<{width}}  {'value':>9}  {'unit':<12}  note"]
    for r in rows:
        out.append(f"{r['case']:<{width}}  {r['value']:9.2f}  {r['unit']:<12}  {r['note']}")
    return "\n".join(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--revolutions", type=int, nargs="+", default=[100, 1000, 10000])
    parser.add_argument("--spr", type=int, default=8, help="samples per revolution (default 8)")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = parser.parse_args()
    rows = run(args)
    print(json.dumps(rows, indent=1) if args.json else format_rows(rows))


if __name__ == "__main__":
    main()
