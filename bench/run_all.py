#!/usr/bin/env python3
"""Every benchmark under bench/, one after the other, and one table of all their figures.

    .venv/bin/python bench/run_all.py [--quick] [--only NAME ...]

Each ``bench/bench_*.py`` runs in its own process (a fresh interpreter, its
own claimed ROS domain where it needs DDS), with the arguments below; the
ones that can print JSON rows do, the others print their own table, which is
read back column by column (the case name, then numeric columns named by the
header line).  A benchmark that fails gives a FAILED row and a non-zero exit
status at the end; the others still run.  Default settings take about five
minutes on two cores (the 10,000-revolution scale run is most of it);
``--quick`` about two.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

BENCH = Path(__file__).resolve().parent
REPO = BENCH.parent

#: name -> (arguments, quick arguments, output format)
KNOWN: Dict[str, Tuple[List[str], List[str], str]] = {
    "bench_integration.py": (["--revolutions", "100"], ["--revolutions", "30"], "table"),
    "bench_fit.py": (["--revolutions", "100"], ["--revolutions", "25"], "table"),
    "bench_recording.py": (["100000"], ["30000"], "table"),
    "bench_csv.py": (["100000"], ["30000"], "table"),
    "bench_rig.py": (["--seeds", "20"], ["--seeds", "3"], "table"),
    "bench_residual_noise.py": (["--seeds", "200"], ["--seeds", "20"], "table"),
    "bench_coverage.py": (["--seeds", "20"], ["--seeds", "4", "--revolutions", "3"], "table"),
    "bench_live.py": (["--json"], ["--json", "--quick"], "json"),
    "bench_scale.py": (["--json"], ["--json", "--revolutions", "100", "1000", "3000"], "json"),
    "bench_data_only.py": ([], ["--revolutions", "20", "100"], "table"),
    "bench_sweep.py": (["--json"], ["--json", "--theory", "16", "--sim", "2", "--search-sets", "16",
                                    "--map-points", "400"], "json"),
    "bench_sweep_memory.py": (["--json"], ["--json", "--big", "100000", "--window", "20", "--small", "400"], "json"),
    "bench_launch_bags.py": ([], ["--runs", "2", "--revolutions", "5"], "table"),
}
TIMEOUT_S = 1200
#: run only when named with --only: these start CPU hogs of their own and take minutes
OPT_IN = frozenset({"bench_soak.py", "bench_launch_bags.py"})

_NUMBER = re.compile(r"^-?[\d,]*\.?\d+(?:[eE][+-]?\d+)?x?%?$")


def _number(token: str) -> Optional[float]:
    if not _NUMBER.match(token):
        return None
    return float(token.replace(",", "").rstrip("x%"))


def parse_table(text: str, benchmark: str) -> List[Dict]:
    """Rows of a plain table: a header line, then lines ending in as many numbers as it has columns.

    The case name is what precedes the numbers; the metric names are the
    header's last tokens.  Lines that are not rows (titles, notes) are skipped.
    """
    lines = [line.rstrip() for line in text.splitlines() if line.strip()]
    rows: List[Dict] = []
    header: Optional[List[str]] = None
    for i, line in enumerate(lines):
        tokens = line.split()
        k = 0
        while k < len(tokens) - 1 and _number(tokens[len(tokens) - 1 - k]) is not None:
            k += 1
        if k == 0:
            header = tokens
            continue
        if header is None or len(header) < k + 1:
            continue
        name = " ".join(tokens[: len(tokens) - k])
        for metric, token in zip(header[-k:], tokens[-k:]):
            rows.append({"benchmark": benchmark, "case": name, "value": _number(token), "unit": metric, "note": ""})
    return rows


def run_one(script: Path, quick: bool) -> Tuple[List[Dict], Optional[str], float]:
    args, quick_args, fmt = KNOWN.get(script.name, ([], [], "table"))
    t0 = time.monotonic()
    try:
        proc = subprocess.run([sys.executable, str(script), *(quick_args if quick else args)], cwd=str(REPO),
                              capture_output=True, text=True, timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        return [], f"timed out after {TIMEOUT_S} s", time.monotonic() - t0
    wall = time.monotonic() - t0
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
        return [], f"exit {proc.returncode}: {last}", wall
    name = script.stem.replace("bench_", "")
    rows = json.loads(proc.stdout) if fmt == "json" else parse_table(proc.stdout, name)
    if not rows:
        return [], "printed no table", wall
    return rows, None, wall


def _fmt(value: float) -> str:
    if value != value:  # NaN
        return "nan"
    if abs(value) >= 1000:
        return f"{value:,.0f}"
    if abs(value) >= 10:
        return f"{value:.1f}"
    return f"{value:.3g}"


def format_table(rows: Sequence[Dict]) -> str:
    cols = [("benchmark", max(9, *(len(r["benchmark"]) for r in rows))),
            ("case", max(4, *(len(r["case"]) for r in rows))),
            ("value", 12), ("unit", max(4, *(len(r["unit"]) for r in rows)))]
    out = ["  ".join(f"{name:<{w}}" if name != "value" else f"{name:>{w}}" for name, w in cols) + "  note"]
    for r in rows:
        value = _fmt(r["value"]) if isinstance(r["value"], (int, float)) else str(r["value"])
        out.append(f"{r['benchmark']:<{cols[0][1]}}  {r['case']:<{cols[1][1]}}  {value:>12}  "
                   f"{r['unit']:<{cols[3][1]}}  {r.get('note', '')}")
    return "\n".join(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter runs of every benchmark")
    parser.add_argument("--only", nargs="+", metavar="NAME", help="only these (e.g. live scale)")
    args = parser.parse_args()
    scripts = sorted(p for p in BENCH.glob("bench_*.py"))
    if args.only:
        scripts = [p for p in scripts if p.stem.replace("bench_", "") in args.only or p.name in args.only]
    else:
        scripts = [p for p in scripts if p.name not in OPT_IN]
    rows: List[Dict] = []
    failed = []
    for script in scripts:
        print(f"run_all: {script.name} ...", file=sys.stderr, flush=True)
        got, error, wall = run_one(script, args.quick)
        name = script.stem.replace("bench_", "")
        if error:
            failed.append(script.name)
            rows.append({"benchmark": name, "case": "FAILED", "value": float("nan"), "unit": "", "note": error})
        rows.extend(got)
        print(f"run_all: {script.name} done in {wall:.0f} s", file=sys.stderr, flush=True)
    print(format_table(rows))
    if failed:
        print(f"run_all: failed: {', '.join(failed)}", file=sys.stderr)
        raise SystemExit(1)


if __name__ == "__main__":
    main()
