"""The fitted cycle's 95% interval covers the truth when the residuals are not white (issue 20).

Runs through the simulator's own stepper and sensor (test/coverage_support.py)
at 90 samples per revolution, 3 revolutions, with the white noise scaled to
carry the same information as the issue's 1e-4 rad every 239 s.  Today's
interval (``ci95_white_deg``, the delta method on white residuals) covers a
wandering bias's truth in about 40% of seeds; the bounds below fail it.  The
long sweeps (20+ seeds, 3 and 8 revolutions, four noises) are
bench/bench_coverage.py.
"""

from __future__ import annotations

import numpy as np
from coverage_support import covers, fit_case, torque_covers, truth_deg

SAMPLES_PER_REVOLUTION = 90


def _runs(noise: str, seeds: int):
    """``(fit, truth, values)`` per seed; a fit that gives no answer (its residuals' lag-1 autocorrelation
    above fitter.MAX_LAG1, say) counts as not covering."""
    return [(result, truth_deg(values), values) for result, values in
            (fit_case(noise, seed, 3, SAMPLES_PER_REVOLUTION) for seed in range(seeds))]


def test_interval_covers_a_wandering_bias():
    """bias_random_walk 1.9e-7 rad/sqrt(s): at least 12 of 16 seeds covered (nominal 15.2)."""
    runs = _runs("bias_random_walk", 16)
    hits = [covers(r, truth) for r, truth, _ in runs]
    white_hits = [covers(r, truth, "ci95_white_deg") for r, truth, _ in runs]
    assert sum(hits) >= 12, (hits, white_hits)
    # every torque's interval too (both drift torques are fitted here)
    for name in ("m21", "m22"):
        torque_hits = [torque_covers(r, values).get(name, False) for r, _, values in runs]
        assert sum(torque_hits) >= 12, (name, torque_hits)
    assert all(r.interval_method == "sandwich_white_walk_torque_noise_moments" for r, _, _ in runs
               if r.status == "ok")


def test_interval_on_white_noise_stays_near_todays():
    """White noise: coverage at least today's and a mean half-width at most twice today's."""
    runs = _runs("white", 12)
    assert all(r.status == "ok" for r, _, _ in runs)
    assert sum(covers(r, truth) for r, truth, _ in runs) >= sum(covers(r, truth, "ci95_white_deg")
                                                               for r, truth, _ in runs)
    mean_half = np.mean([r.half_width_deg for r, _, _ in runs])
    mean_white = np.mean([0.5 * (r.ci95_white_deg[1] - r.ci95_white_deg[0]) for r, _, _ in runs])
    assert mean_half <= 2.0 * mean_white, (mean_half, mean_white)
