#!/usr/bin/env python3
"""Calibration of the fitted cycle's 95% interval: coverage over seeds, beside today's (white) interval.

    .venv/bin/python bench/bench_coverage.py [--seeds 20] [--revolutions 3 8]
                                             [--noises white bias_random_walk ...] [--samples-per-revolution 360]

The issue-20 case (test/coverage_support.py: polar base at Moscow, m21 = m22 =
0.1, started 24 deg off its cycle, nominal torques 30% off, white noise 1e-4 rad
every 239 s) through the simulator's own stepper and sensor, with one more
noise: none, a bias random walk of 1.9e-7 rad/sqrt(s), a Gauss-Markov bias
instability (1e-4 rad, 2e4 s), a random drift torque (density 1e-9).  For each
noise and length: fits that answered, how many of them the 95% interval
(``ci95_deg``) and today's delta-method interval on white residuals
(``ci95_white_deg``) cover, both mean half-widths, and the error RMS (degrees);
then the torques' 95% intervals (``torques_ci95``): of every fitted torque of
those fits, how many cover the true torque (the least covered torque's count
in brackets).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))

from coverage_support import NOISES, covers, fit_case, torque_covers, truth_deg  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--revolutions", type=float, nargs="+", default=[3.0, 8.0])
    ap.add_argument("--noises", nargs="+", default=list(NOISES), choices=list(NOISES))
    ap.add_argument("--samples-per-revolution", type=int, default=360)
    args = ap.parse_args(argv)
    print(f"# {args.seeds} seeds, {args.samples_per_revolution} samples per revolution")
    print(f"{'noise':<17} {'revs':>4} {'ok':>3} {'cover':>5} {'cover_white':>11} {'half_deg':>9} "
          f"{'half_white_deg':>14} {'err_rms_deg':>11} {'torques':>9} {'worst':>5} {'cpu_s':>6}")
    for revs in args.revolutions:
        for noise in args.noises:
            c0 = time.process_time()
            hit = hit_white = 0
            half, half_white, err = [], [], []
            torque_hits: dict = {}
            for seed in range(args.seeds):
                r, values = fit_case(noise, seed, revs, args.samples_per_revolution)
                if r.status != "ok":
                    continue
                truth = truth_deg(values)
                hit += covers(r, truth)
                hit_white += covers(r, truth, "ci95_white_deg")
                half.append(r.half_width_deg)
                half_white.append(0.5 * (r.ci95_white_deg[1] - r.ci95_white_deg[0]))
                err.append(r.mean_rho_deg - truth)
                for name, hit_torque in torque_covers(r, values).items():
                    torque_hits.setdefault(name, []).append(hit_torque)
            hits = [sum(v) for v in torque_hits.values()]
            torques = f"{sum(hits)}/{sum(len(v) for v in torque_hits.values())}"
            worst = min(hits) if hits else 0
            rms = math.sqrt(float(np.mean(np.square(err)))) if err else math.nan
            print(f"{noise:<17} {revs:4g} {len(err):3d} {hit:5d} {hit_white:11d} {np.mean(half):9.4f} "
                  f"{np.mean(half_white):14.4f} {rms:11.4f} {torques:>9} {worst:5d} {time.process_time() - c0:6.1f}",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
