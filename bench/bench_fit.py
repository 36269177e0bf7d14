#!/usr/bin/env python3
"""Cost and precision of the fitted cycle against revolutions of data, fed as the monitor feeds it.

    .venv/bin/python bench/bench_fit.py [--scenario moscow_stable] [--sigma 1e-3]
                                        [--revolutions 100] [--window 10] [--seed 1]

Truth from the simulator's integrator (360 samples per revolution), seeded
Gaussian noise on both angles; one sample at a time into
:class:`gyro_monitor.cycle_fit.CycleFitter`, one ``refit()`` at the end of
every revolution (warm-started from the previous one).  Prints a table per
refit for revolutions 1..20, then every 10th: wall and CPU seconds of the
refit (CPU is the figure to read on a shared machine),
Levenberg-Marquardt iterations, samples in the window, the fitted mean rho,
its 95% half-width, its error against the exact cycle of the true torques,
and the status.  The last line gives the largest refit CPU time once the
window is full, to show it stays bounded.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gyro_monitor.cycle_fit import CycleFitter  # noqa: E402
from gyro_sim.model.stepper import esg_params, make_stepper, sample_period_s  # noqa: E402
from gyro_sim.params import load_params_file, resolve  # noqa: E402
from gyro_sim.resources import scenario_file  # noqa: E402
from gyro_sim.theory import exact  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="moscow_stable")
    ap.add_argument("--sigma", type=float, default=1e-3)
    ap.add_argument("--revolutions", type=int, default=100)
    ap.add_argument("--window", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)

    values = resolve(load_params_file(scenario_file(args.scenario)))
    truth = [c for c in exact.cycles(esg_params(values)) if c.stable]
    truth_deg = truth[0].mean_rho_deg if truth else math.nan
    stepper = make_stepper(values)
    dt = sample_period_s(values)
    per_rev = int(values["samples_per_revolution"])
    rng = np.random.default_rng(args.seed)
    fitter = CycleFitter(values, {"window_revolutions": args.window})
    print(f"# {args.scenario}, sigma {args.sigma:g} rad, seed {args.seed}, window {args.window:g} revolutions, "
          f"exact cycle {truth_deg:.4f} deg")
    # numbers last, so that run_all.py reads the rows (the case is "revolution N status")
    print(f"{'revolution':>10} {'status':<15} {'rho_deg':>9} {'half_width_deg':>14} {'error_deg':>9} "
          f"{'refit_s':>8} {'cpu_s':>7} {'noise_cpu':>9} {'iter':>4} {'samples':>7}")
    full_times, noise_times = [], []
    for rev in range(1, args.revolutions + 1):
        for j in range(per_rev):
            stepper.advance(dt)
            a1, a2 = stepper.positions()
            i = (rev - 1) * per_rev + j + 1
            noise = rng.standard_normal(2) * args.sigma
            fitter.add(i * dt * values["earth_rate"], a1 + noise[0], a2 + noise[1])
        t0, c0 = time.perf_counter(), time.process_time()
        r = fitter.refit()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        c0 = time.process_time()
        r.residual_noise  # noqa: B018 (the report's Allan analysis, worked out when first asked for)
        noise_cpu = time.process_time() - c0
        if rev > args.window:
            full_times.append(cpu)
            noise_times.append(noise_cpu)
        if rev <= 20 or rev % 10 == 0:
            rho = f"{r.mean_rho_deg:9.4f}" if r.mean_rho_deg is not None else f"{'-':>9}"
            hw = f"{r.half_width_deg:14.4f}" if r.half_width_deg is not None else f"{'-':>14}"
            err = f"{r.mean_rho_deg - truth_deg:9.4f}" if r.mean_rho_deg is not None else f"{'-':>9}"
            print(f"{rev:10d} {r.status:<15} {rho} {hw} {err} {wall:8.3f} {cpu:7.3f} {noise_cpu:9.3f} "
                  f"{r.iterations:4d} {r.samples_used:7d}", flush=True)
    # the same window fitted from scratch (a monitor that starts late, or a bag read at once)
    cold = CycleFitter(values, {"window_revolutions": args.window})
    for t, a1, a2 in zip(fitter._tau, fitter._a1, fitter._a2):
        cold.add(t, a1, a2)
    t0, c0 = time.perf_counter(), time.process_time()
    r = cold.refit()
    print(f"# cold refit of the last window ({r.samples_used} samples): {time.perf_counter() - t0:.3f} s wall, "
          f"{time.process_time() - c0:.3f} s CPU, {r.status}, rho {r.mean_rho_deg}")
    if full_times:
        print(f"# window full (revolutions {int(args.window) + 1}..{args.revolutions}): refit CPU max "
              f"{max(full_times):.3f} s, median {float(np.median(full_times)):.3f} s; the residuals' Allan "
              f"analysis when reported, median {float(np.median(noise_times)):.3f} s more")
    return 0


if __name__ == "__main__":
    sys.exit(main())
