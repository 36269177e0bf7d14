#!/usr/bin/env python3
"""Rows/s of the rig CSV reader (gyro_sim.rigdata.read_csv_log), target: 100,000 rows in under 1 s.

    .venv/bin/python bench/bench_csv.py [ROWS] [--repeat 3]

A rig's log as the issue describes it: comment lines, a header, a temperature
column beside the angles, 120 s sampling with jitter, degrees wrapped to
+-180 as encoders report them, an empty cell now and then, written once to a
temporary file.  Two time formats: epoch seconds and ISO 8601 with an offset.
Each case is read ``--repeat`` times; the table gives the best and the first
(cold) wall time and rows/s of the best.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from datetime import datetime, timedelta, timezone
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gyro_sim.rigdata import read_csv_log  # noqa: E402

U = 7.292115e-5


def write_log(path: Path, rows: int, iso: bool, seed: int = 1) -> None:
    rng = np.random.default_rng(seed)
    t = 1_767_225_600.0 + np.cumsum(rng.uniform(110.0, 130.0, rows))
    a1 = np.degrees(np.mod(-2.0 + U * (t - t[0]) + np.pi, 2 * np.pi) - np.pi)
    a2 = np.degrees(0.3 + 0.1 * np.sin(U * (t - t[0])))
    start = datetime.fromtimestamp(t[0], tz=timezone(timedelta(hours=1)))
    with open(path, "w") as f:
        f.write("# rig 7 gimbal log\n# outer and inner ring encoders, degrees\ntime,temp_c,outer,inner\n")
        for i in range(rows):
            stamp = (start + timedelta(seconds=float(t[i] - t[0]))).isoformat() if iso else f"{t[i]:.3f}"
            outer = "" if i % 997 == 5 else f"{a1[i]:.6f}"
            f.write(f"{stamp},21.{i % 10},{outer},{a2[i]:.6f}\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rows", nargs="?", type=int, default=100_000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    print(f"{args.rows} rows, best of {args.repeat}")
    print(f"{'case':<16} {'best_s':>8} {'first_s':>8} {'rows/s':>10}")
    with tempfile.TemporaryDirectory() as tmp:
        for name, iso in (("epoch seconds", False), ("ISO-8601 times", True)):
            path = Path(tmp) / f"{'iso' if iso else 'epoch'}.csv"
            write_log(path, args.rows, iso)
            times = []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                series = read_csv_log(path, "alpha1=outer,alpha2=inner", units="deg")
                times.append(time.perf_counter() - t0)
            assert len(series) + series.samples_skipped == args.rows
            print(f"{name:<16} {min(times):>8.3f} {times[0]:>8.3f} {args.rows / min(times):>10,.0f}")


if __name__ == "__main__":
    main()
