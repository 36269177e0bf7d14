#!/usr/bin/env python3
"""gyro_sweep's memory against a campaign's size: a big campaign's first minute against a small one run whole.

    .venv/bin/python bench/bench_sweep_memory.py [--big N] [--window S] [--small N] [--tree DIR] [--json]

* ``big``: a ``--big``-point (1,000,000 by default) theory campaign, the
  (m21, m22) grid of bench_sweep.py's map, run with ``--max-points`` raised to
  its size on a local cluster of 2 workers, interrupted with SIGINT after
  ``--window`` seconds (60 by default) -- Ctrl-C, as a user stops it: the
  journal is compacted into results.parquet and the cluster closed;
* ``small``: the same kind of campaign of ``--small`` points (10,000), run whole.

Each run's memory is sampled every 0.2 s with psutil: the peak RSS of the
gyro_sweep process itself (the client, the scheduler, the campaign's points,
the journal's ids, the compaction at the end) and the peak of the sum over it
and its children (the workers and their nannies).  Also reported: the points
journaled, the time to the first journaled point, and the wall time.
``--tree DIR`` runs gyro_sweep from another checkout (say, one of an older
commit) for a before/after comparison.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Dict, List, Optional

import psutil
import yaml

REPO = Path(__file__).resolve().parent.parent
SAMPLE_S = 0.2


def grid(points: int) -> Dict[str, Any]:
    side = max(1, int(round(points ** 0.5)))
    return {"base": {"scenario": "moscow_stable"}, "mode": "theory",
            "axes": {"m21": {"linspace": [0.02, 0.2, side]}, "m22": {"linspace": [0.02, 0.2, max(1, points // side)]}}}


def _rss(proc: psutil.Process) -> "tuple[int, int]":
    """RSS of the process and of it plus its children, bytes (0 for what has gone)."""
    own = total = 0
    try:
        own = total = proc.memory_info().rss
        for child in proc.children(recursive=True):
            try:
                total += child.memory_info().rss
            except psutil.NoSuchProcess:
                pass
    except psutil.NoSuchProcess:
        pass
    return own, total


def run(points: int, window_s: Optional[float], tree: Path) -> Dict[str, Any]:
    """gyro_sweep on a ``points``-point grid, SIGINT after ``window_s`` (None: to the end)."""
    with tempfile.TemporaryDirectory() as tmp:
        camp = Path(tmp) / "camp.yaml"
        camp.write_text(yaml.safe_dump(grid(points)))
        out = Path(tmp) / "out"
        journal = out / "journal.jsonl"
        # a checkout from before --max-points had no limit to raise
        limit = ["--max-points", str(points)] if "--max-points" in (tree / "gyro_sim/app/sweep.py").read_text() else []
        t0 = time.monotonic()
        proc = subprocess.Popen([sys.executable, "-m", "gyro_sim.app.sweep", str(camp), "-o", str(out), "--workers",
                                 "2", "--quiet", *limit], cwd=tree,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        ps = psutil.Process(proc.pid)
        peak_own = peak_total = 0
        first_s = None
        interrupted = False
        while proc.poll() is None:
            own, total = _rss(ps)
            peak_own, peak_total = max(peak_own, own), max(peak_total, total)
            now = time.monotonic() - t0
            if first_s is None and journal.exists() and journal.stat().st_size > 0:
                first_s = now
            if window_s is not None and now >= window_s and not interrupted:
                proc.send_signal(signal.SIGINT)
                interrupted = True
            time.sleep(SAMPLE_S)
        wall = time.monotonic() - t0
        stderr = proc.stderr.read()
        proc.stderr.close()
        if proc.returncode not in (0, 130) or (proc.returncode == 130) != interrupted:
            raise SystemExit(f"gyro_sweep exited {proc.returncode}: {stderr}")
        done = journal.read_bytes().count(b"\n") if journal.exists() else 0
        table = (out / "results.parquet").exists()
    return {"points": points, "window_s": window_s, "wall_s": wall, "journaled": done, "first_point_s": first_s,
            "peak_own_mib": peak_own / 2 ** 20, "peak_total_mib": peak_total / 2 ** 20, "results_written": table}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--big", type=int, default=1_000_000, help="points of the interrupted campaign (1,000,000)")
    ap.add_argument("--window", type=float, default=60.0, help="seconds before its SIGINT (60)")
    ap.add_argument("--small", type=int, default=10_000, help="points of the campaign run whole (10,000; 0: none)")
    ap.add_argument("--tree", type=Path, default=REPO, help="the checkout to run gyro_sweep from (this one)")
    ap.add_argument("--json", action="store_true", help="JSON rows instead of the table")
    args = ap.parse_args()
    results: List[Dict[str, Any]] = [run(args.big, args.window, args.tree)]
    if args.small:
        results.append(run(args.small, None, args.tree))
    if args.json:  # run_all.py's rows: benchmark, case, value, unit, note
        rows = []
        for r in results:
            case = (f"{r['points']:,} theory points, first {r['window_s']:.0f} s" if r["window_s"] is not None
                    else f"{r['points']:,} theory points, whole")
            rows += [{"benchmark": "sweep_memory", "case": case, "value": r[k], "unit": u, "note": "2 workers"}
                     for k, u in (("peak_own_mib", "MiB peak RSS, gyro_sweep"),
                                  ("peak_total_mib", "MiB peak RSS, with workers"),
                                  ("journaled", "points journaled"), ("wall_s", "s wall"))]
        print(json.dumps(rows))
        return
    print(f"{'case':<36} {'gyro_sweep MiB':>14} {'with workers MiB':>16} {'journaled':>9} {'first pt s':>10} "
          f"{'wall s':>7}")
    for r in results:
        case = (f"{r['points']:,} points, SIGINT at {r['window_s']:.0f} s" if r["window_s"] is not None
                else f"{r['points']:,} points, whole")
        first = f"{r['first_point_s']:.1f}" if r["first_point_s"] is not None else "--"
        print(f"{case:<36} {r['peak_own_mib']:>14.0f} {r['peak_total_mib']:>16.0f} {r['journaled']:>9} {first:>10} "
              f"{r['wall_s']:>7.1f}")


if __name__ == "__main__":
    main()
