#!/usr/bin/env python3
"""Integration speed of the simulator's integrator against scipy's DOP853, in one run.

    .venv/bin/python bench/bench_integration.py [--revolutions 200] [--repeat 3]

Both produce the simulator's output (mu on the grid of 360 samples per
revolution) for the Moscow case of seed 000 (config/moscow_stable.yaml,
rho0 = 60 deg).  The baseline is ``scipy.integrate.solve_ivp(method="DOP853")``
on the vector form written with numpy cross products at rtol 1e-10; the
reference for both errors is the same vector form at rtol 1e-13.  Prints a
table: revolutions per wall second, right-hand-side calls per revolution,
max |error in mu|, and the speed-up.  Each is timed ``--repeat`` times, the
two alternating, and the fastest run of each counts: on a shared machine the
slower runs measure the other jobs.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gyro_sim.model.esg import k_from_rho_sigma, vector_rhs_numpy  # noqa: E402
from gyro_sim.model.stepper import EsgStepper, esg_params  # noqa: E402
from gyro_sim.params import load_params_file, resolve  # noqa: E402
from gyro_sim.resources import scenario_file  # noqa: E402

TWO_PI = 2.0 * math.pi


def ours(values, revolutions: int):
    spr = values["samples_per_revolution"]
    stepper = EsgStepper(values)
    mu = np.empty(revolutions * spr)
    t0 = time.perf_counter()
    for i in range(revolutions * spr):
        stepper.advance_tau(TWO_PI / spr)
        mu[i] = stepper.spin_axis()[2]
    return mu, time.perf_counter() - t0, stepper.calls


def scipy_vector(values, revolutions: int, rtol: float):
    params = esg_params(values)
    spr = values["samples_per_revolution"]
    rhs = vector_rhs_numpy(params)
    calls = [0]

    def counted(t, k):
        calls[0] += 1
        return rhs(t, k)

    k0 = np.array(k_from_rho_sigma(math.radians(values["rho0_deg"]), math.radians(values["sigma0_deg"])))
    taus = np.arange(1, revolutions * spr + 1) * TWO_PI / spr
    t0 = time.perf_counter()
    sol = solve_ivp(counted, (0.0, taus[-1]), k0, method="DOP853", rtol=rtol, atol=rtol * 1e-2, t_eval=taus)
    elapsed = time.perf_counter() - t0
    assert sol.success, sol.message
    return sol.y[2], elapsed, calls[0]


def rows(revolutions: int, repeat: int = 3):
    values = resolve(load_params_file(scenario_file("moscow_stable")))
    ref, _, _ = scipy_vector(values, revolutions, 1e-13)
    t_ours = t_base = math.inf
    for _ in range(repeat):
        mu_ours, t, n_ours = ours(values, revolutions)
        t_ours = min(t_ours, t)
        mu_base, t, n_base = scipy_vector(values, revolutions, 1e-10)
        t_base = min(t_base, t)
    return [
        ("gyro_sim DOP853 + dense output, gimbal angles (default)", revolutions / t_ours, n_ours / revolutions,
         float(np.max(np.abs(mu_ours - ref))), t_base / t_ours),
        ("scipy DOP853 vector form, rtol 1e-10", revolutions / t_base, n_base / revolutions,
         float(np.max(np.abs(mu_base - ref))), 1.0),
    ]


def table(revolutions: int = 200, repeat: int = 3) -> str:
    out = [f"integration, moscow_stable, {revolutions} revolutions, 360 samples/rev "
           f"(error vs DOP853 at rtol 1e-13)",
           f"{'integrator':<52} {'rev/s':>9} {'rhs/rev':>9} {'max|dmu|':>10} {'speed-up':>9}"]
    for name, rate, calls, err, speed in rows(revolutions, repeat):
        out.append(f"{name:<52} {rate:9.1f} {calls:9.0f} {err:10.1e} {speed:8.2f}x")
    return "\n".join(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--revolutions", type=int, default=200)
    parser.add_argument("--repeat", type=int, default=3, help="timed runs of each; the fastest counts")
    args = parser.parse_args()
    print(table(args.revolutions, args.repeat))


if __name__ == "__main__":
    main()
