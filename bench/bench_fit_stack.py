#!/usr/bin/env python3
"""What the fitted cycle costs the in-process ``gyro_stack``: samples per second with and without it.

    .venv/bin/python bench/bench_fit_stack.py [--runs N] [--revolutions R] [--scenario NAME]

Runs ``gyro_stack --no-bag --no-plot --json`` on the same scenario with
``fit_mode`` disabled (today's stack) and with the default (``auto``: the refits on
a worker process), alternating A B A B so that a noisy machine's drift hits
both alike, and prints each run's samples/s (published samples over the run's
wall time, start-up excluded) and the ratio of the medians.  The run is fixed
in length (the monitor never settles: hold_revolutions 10^6) so that both
modes publish the same samples.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "test"))

from support import claim_domain, ros_env  # noqa: E402


def one(mode: str, args, env) -> dict:
    cmd = [sys.executable, "-m", "gyro_sim.app.stack", "--scenario", args.scenario, "--no-bag", "--no-plot",
           "--json", "--quiet", "--revolutions", str(args.revolutions), "--set", "hold_revolutions=1000000",
           "--set", f"fit_mode={mode}"]
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=1800)
    if proc.returncode != 0:
        raise SystemExit(f"gyro_stack failed ({mode}):\n{proc.stderr[-2000:]}")
    out = json.loads(proc.stdout)
    fit = out.get("fitted_cycle") or {}
    return {"mode": mode, "samples": out["samples_published"], "wall_s": out["wall_s"],
            "rate": out["samples_published"] / out["wall_s"], "fit": fit.get("status"),
            "fit_revolutions": fit.get("revolutions_used")}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=3, help="runs of each mode (default 3)")
    p.add_argument("--revolutions", type=int, default=30)
    p.add_argument("--scenario", default="moscow_rig")
    args = p.parse_args()
    env = {**os.environ, **ros_env(claim_domain())}
    rows = []
    for _ in range(args.runs):
        for mode in ("disabled", "auto"):
            rows.append(one(mode, args, env))
    print(f"gyro_stack --scenario {args.scenario}, {args.revolutions} revolutions, {args.runs} runs each, A B A B")
    print(f"{'fit_mode':<10} {'run':>4} {'samples':>8} {'wall_s':>8} {'samples/s':>10}  fitted cycle")
    for i, r in enumerate(rows):
        print(f"{r['mode']:<10} {i // 2 + 1:>4} {r['samples']:>8} {r['wall_s']:>8.2f} {r['rate']:>10.0f}  "
              f"{r['fit'] or '-'}")
    med = {m: statistics.median(r["rate"] for r in rows if r["mode"] == m) for m in ("disabled", "auto")}
    print(f"median samples/s: disabled {med['disabled']:.0f}, auto {med['auto']:.0f}; "
          f"with fitting {100.0 * med['auto'] / med['disabled']:.0f} % of without")


if __name__ == "__main__":
    main()
