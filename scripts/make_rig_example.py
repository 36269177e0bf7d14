"""Write examples/rig7_log.csv: a rig logger's CSV as the simulator's sensor model would give it.

The project's own stepper (seed 000's model) seen through its sensor (white noise, bias,
quantisation), sampled every 10 minutes with jitter and 2% of the samples dropped, one 4 h gap
where the logger was off; the outer ring's encoder counts the other way and both report degrees
wrapped to +-180.  Run: ``.venv/bin/python scripts/make_rig_example.py`` (deterministic).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from gyro_sim.rigdata.simulated import simulate_log

#: the truth the log is written from (the instrument file, examples/rig7_instrument.yaml, knows only m21)
TRUTH = {"model": "esg", "latitude_deg": 55.8, "base": "polar", "m11": 0.005, "m12": 0.005, "m21": 0.1,
         "m22": 0.1, "mc1": 0.002, "mc2": -0.002, "rho0_deg": 52.0, "noise_sigma_rad": [2e-4, 2e-4],
         "bias_rad": [1e-3, -5e-4], "quantization_rad": 1e-4, "noise_seed": 7}
START_S = 1_767_225_600.0  # 2026-01-01T00:00:00Z
HOURS, DT_S = 60.0, 600.0
OUT = Path(__file__).resolve().parents[1] / "examples" / "rig7_log.csv"


def main() -> None:
    t_s, a1, a2 = simulate_log(TRUTH, HOURS, DT_S, jitter=0.1, drop=0.02, gap_start_h=52.0, gap_h=4.0, seed=7)
    temp_rng = np.random.default_rng(8)  # the logger's other column, ignored by the readers
    lines = ["# rig 7, bench B: gimbal encoders, degrees, wrapped to +-180",
             "# the outer ring's encoder counts the other way (read it as alpha1=-outer_deg)",
             "# written by scripts/make_rig_example.py from the simulator's model and sensor",
             "time,temp_c,outer_deg,inner_deg"]
    for t, x, y in zip(t_s, a1, a2):
        outer = -math.degrees(math.remainder(x, 2 * math.pi))
        lines.append(f"{START_S + t:.3f},{21.0 + temp_rng.normal(0, 0.2):.1f},{outer:.5f},{math.degrees(y):.5f}")
    OUT.write_text("\n".join(lines) + "\n")
    print(f"{OUT}: {len(lines) - 4} rows")


if __name__ == "__main__":
    main()
