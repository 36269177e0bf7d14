#!/usr/bin/env python3
"""Cost of the data-only prediction (gyro_monitor.data_only_cycle) against revolutions used.

    .venv/bin/python bench/bench_data_only.py [--revolutions 20 50 100 200 400] [--sigma 1e-3]

moscow_stable (config/moscow_stable.yaml, rho0 = 60 deg) from the
simulator's stepper, seeded Gaussian noise on both angles.  For each run
length: microseconds per ``add`` (the per-sample cost, including the fits at
each section crossing), milliseconds per ``prediction()`` (the fit over every
kept revolution, paid once per revolution at most: it is cached until the
next one closes), the degree chosen and the 95% half-widths it reports.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gyro_monitor.data_only_cycle import DataOnlyPredictor  # noqa: E402
from gyro_sim.model.stepper import make_stepper, sample_period_s  # noqa: E402
from gyro_sim.params import load_params_file, resolve  # noqa: E402
from gyro_sim.resources import scenario_file  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--revolutions", type=int, nargs="+", default=[20, 50, 100, 200, 400])
    parser.add_argument("--sigma", type=float, default=1e-3, help="noise on each angle, rad")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    values = resolve(dict(load_params_file(scenario_file("moscow_stable"))))
    spr = int(values["samples_per_revolution"])
    dt = sample_period_s(values)
    n = max(args.revolutions) * spr
    stepper = make_stepper(values)
    alpha = np.empty((n, 2))
    for i in range(n):
        stepper.advance(dt)
        alpha[i] = stepper.positions()
    alpha += args.sigma * np.random.default_rng(args.seed).standard_normal(alpha.shape)
    tau = np.arange(1, n + 1) * dt * values["earth_rate"]
    print(f"data-only prediction, moscow_stable, sigma {args.sigma:g} rad, seed {args.seed}")
    print(f"{'case':<18} {'us_per_sample':>14} {'fit_ms':>8} {'used':>6} {'degree':>7} {'q_hw95':>8} "
          f"{'mean_hw95_deg':>14}")
    for revs in args.revolutions:
        m = revs * spr
        pred = DataOnlyPredictor(values)
        t0 = time.perf_counter()
        for t, (a1, a2) in zip(tau[:m], alpha[:m]):
            pred.add(t, a1, a2)
        t1 = time.perf_counter()
        p = pred.prediction()
        t2 = time.perf_counter()
        q_hw = (p.multiplier_ci95[1] - p.multiplier_ci95[0]) / 2 if p.multiplier_ci95 else float("nan")
        m_hw = (p.mean_rho_ci95_deg[1] - p.mean_rho_ci95_deg[0]) / 2 if p.mean_rho_ci95_deg else float("nan")
        print(f"{'revolutions_' + str(revs):<18} {(t1 - t0) / m * 1e6:>14.2f} {(t2 - t1) * 1e3:>8.2f} "
              f"{p.revolutions_used:>6d} {p.degree or 0:>7d} {q_hw:>8.5f} {m_hw:>14.5f}")


if __name__ == "__main__":
    main()
