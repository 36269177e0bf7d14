#!/usr/bin/env python3
"""Calibration of gyro_monitor.residual_noise over seeds: the noise terms against the truth.

    .venv/bin/python bench/bench_residual_noise.py [--seeds 200]

The issue's case: white noise sigma = 1e-4 rad sampled every 239 s, 1080 samples (3 revolutions), drawn
by gyro_sim's sensor on a zero truth, without and with a random-walk bias of 1.9e-7 rad/sqrt(s).  Per case:
the white term's range over sigma and how often its 95% interval covers sigma, how often the walk term is
null, within a factor 3 of the truth (with the walk) or under a third of 1.9e-7 (without), how often its
interval covers the truth, and the time per analysis (two angles).  docs/noise.md quotes these figures.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gyro_monitor.residual_noise import residual_noise  # noqa: E402
from gyro_sim.model.sensor import Sensor  # noqa: E402
from gyro_sim.params import resolve  # noqa: E402

TAU0, N_SAMPLES, SIGMA, WALK = 239.0, 1080, 1e-4, 1.9e-7


def case(walk: float, seeds: int) -> str:
    t = np.arange(1, N_SAMPLES + 1) * TAU0
    white, white_cover, null, good, cover = [], [], [], [], []
    start = time.perf_counter()
    for seed in range(seeds):
        sensor = Sensor(resolve({"noise_seed": seed, "noise_sigma_rad": [SIGMA, SIGMA],
                                 "bias_random_walk": [walk, walk]}))
        y = np.array([sensor.measure((0.0, 0.0), TAU0) for _ in range(N_SAMPLES)])
        for terms in residual_noise(t, y).noise_terms:
            w, n = terms.white_rad, terms.bias_random_walk_rad_per_sqrt_s
            white.append(w.value / SIGMA)
            white_cover.append(w.ci95[0] <= SIGMA <= w.ci95[1])
            null.append(n.null)
            if walk:
                good.append(not n.null and walk / 3 < n.value < 3 * walk)
            else:
                good.append(n.null or n.value < WALK / 3)
            cover.append(n.ci95[0] <= walk <= n.ci95[1])
    per_run_ms = 1e3 * (time.perf_counter() - start) / seeds
    name = "white+walk" if walk else "white"
    return (f"{name:<14} {min(white):9.3f} {max(white):9.3f} {np.mean(white_cover):9.2f} {np.mean(null):9.2f} "
            f"{np.mean(good):9.2f} {np.mean(cover):9.2f} {per_run_ms:9.0f}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=200)
    args = p.parse_args()
    print(f"{args.seeds} seeds x 2 angles; good: within x3 of the walk (with one), else null or < 1/3 of {WALK:g}")
    print(f"{'case':<14} {'W_min':>9} {'W_max':>9} {'W_cover':>9} {'N_null':>9} {'N_good':>9} {'N_cover':>9} "
          f"{'ms':>9}")
    for walk in (0.0, WALK):
        print(case(walk, args.seeds), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
