#!/usr/bin/env python3
"""A rig's three-day CSV through gyro_monitor's rig path, over seeds: accuracy, coverage, wall time.

    .venv/bin/python bench/bench_rig.py [--seeds 20]

The issue's case: a polar base at 55.8 deg, all six torques non-zero and unknown to the instrument
file (it names none), the axis started 30 deg off its cycle (rho0 68 deg, cycle 38.17 deg); three days
logged every 120 s with +-20% jitter, 3% drops and a 6 h stop, by the simulator's sensor (white noise
2e-4 rad, bias, quantisation 1e-4 rad), written as a CSV in degrees wrapped to +-180.  Per seed: the
fitted cycle's error against the exact cycle of the true torques, whether its 95% interval covers it,
whether each torque's 95% interval (value +- 1.96 sd) covers the truth, and the wall time of reading
the CSV and analysing it (``read_csv_log`` + ``analyse_series``, what ``gyro_monitor --csv`` runs).
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gyro_sim.app.rig_analysis import analyse_series  # noqa: E402
from gyro_sim.model.stepper import esg_params  # noqa: E402
from gyro_sim.params import resolve  # noqa: E402
from gyro_sim.rigdata import instrument_from_values, read_csv_log, simulate_log  # noqa: E402
from gyro_sim.theory import exact  # noqa: E402

SITE = {"model": "esg", "latitude_deg": 55.8, "base": "polar"}
TORQUES = {"m11": 0.005, "m12": 0.005, "m21": 0.1, "m22": 0.1, "mc1": 0.002, "mc2": -0.002}
Z95 = 1.959963984540054


def one(seed: int, directory: Path, truth_deg: float) -> dict:
    values = resolve({**SITE, **TORQUES, "rho0_deg": 68.0, "noise_sigma_rad": [2e-4, 2e-4],
                      "bias_rad": [1e-3, -5e-4], "quantization_rad": 1e-4, "noise_seed": seed})
    t_s, a1, a2 = simulate_log(values, 72.0, 120.0, jitter=0.2, drop=0.03, gap_start_h=30.0, gap_h=6.0, seed=seed)
    path = directory / f"rig_{seed}.csv"
    rows = [f"{1.7e9 + t:.3f},{math.degrees(math.remainder(x, 2 * math.pi)):.6f},{math.degrees(y):.6f}"
            for t, x, y in zip(t_s, a1, a2)]
    path.write_text("# simulated rig\ntime,alpha1,alpha2\n" + "\n".join(rows) + "\n")
    inst = instrument_from_values(SITE, "bench")
    t0 = time.perf_counter()
    out = analyse_series(read_csv_log(path, None, "deg", inst.unwrapping()), inst)
    wall = time.perf_counter() - t0
    fit = out["fitted_cycle"]
    ok = fit["status"] == "ok"
    covered = {n: r["identifiable"] and abs(r["value"] - TORQUES[n]) <= Z95 * r["sd"]
               for n, r in out["torques"].items()} if ok else {}
    return {"seed": seed, "rows": len(t_s), "status": fit["status"], "wall_s": wall,
            "error_deg": fit["mean_rho_deg"] - truth_deg if ok else math.nan,
            "covers": ok and fit["ci95_deg"][0] <= truth_deg <= fit["ci95_deg"][1],
            "half_deg": 0.5 * (fit["ci95_deg"][1] - fit["ci95_deg"][0]) if ok else math.nan,
            "torques_covered": covered}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    args = parser.parse_args()
    truth = [c for c in exact.cycles(esg_params(resolve({**SITE, **TORQUES}))) if c.stable][0].mean_rho_deg
    print(f"exact cycle of the true torques: {truth:.5f} deg")
    print("case rows wall_s error_deg half_deg covers torques_covered")
    results = []
    with tempfile.TemporaryDirectory() as d:
        for seed in range(args.seeds):
            r = one(seed, Path(d), truth)
            results.append(r)
            # one table row per seed (run_all.py reads the numbers; a fit that is not ok has nan figures)
            print(f"seed_{r['seed']}_{r['status']} {r['rows']} {r['wall_s']:.2f} {r['error_deg']:.4f} "
                  f"{r['half_deg']:.4f} {int(r['covers'])} {sum(r['torques_covered'].values())}", flush=True)
    n = len(results)
    within = sum(abs(r["error_deg"]) < 0.1 for r in results)
    covers = sum(r["covers"] for r in results)
    per_torque = {name: sum(r["torques_covered"].get(name, False) for r in results) for name in TORQUES}
    walls = sorted(r["wall_s"] for r in results)
    print(f"summary: within 0.1 deg: {within}/{n}; cycle interval covers: {covers}/{n}; torque intervals cover: "
          + ", ".join(f"{k} {v}/{n}" for k, v in per_torque.items())
          + f"; wall per 3-day CSV: median {walls[n // 2]:.2f} s, max {walls[-1]:.2f} s")


if __name__ == "__main__":
    main()
