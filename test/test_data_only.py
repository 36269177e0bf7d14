"""The data-only prediction (gyro_monitor.data_only_cycle) on noisy angles from the real model.

Trajectories come from the simulator's own stepper on its sample grid
(``make_stepper(values)``, one ``advance(sample_period_s(values))`` per
sample); noise is added with numpy's default_rng, seeded, the seed in every
assertion message.  Reference numbers are the full model's cycles from
:func:`gyro_sim.theory.exact.cycles` (moscow_stable: mean rho 38.3466 deg,
multiplier 0.7737; moscow_realistic: 38.1830 deg).
"""

from __future__ import annotations

import functools
import json
import math
from typing import Any, Dict, Tuple

import numpy as np
import pytest
from estimator_support import values_key
from reference import MOSCOW_STABLE
from support import scenario

from gyro_monitor.data_only_cycle import (
    STATUS_NOT_ENOUGH_DATA,
    STATUS_OK,
    DataOnlyOptions,
    DataOnlyPredictor,
    RevolutionSummary,
    fit_cycle,
    predict_from_samples,
    summarize_revolutions,
)
from gyro_sim.model.stepper import esg_params, make_stepper, sample_period_s
from gyro_sim.theory import exact

#: all six torques on a polar base (an acceptance case of the fitted cycle too)
SIX_TORQUES = {"m11": 0.03, "m12": 0.02, "mc1": 0.02, "mc2": -0.02}


@functools.lru_cache(maxsize=None)
def _trajectory(key: Tuple, revolutions: int) -> Tuple[np.ndarray, np.ndarray]:
    values = dict(key)
    stepper = make_stepper(values)
    dt = sample_period_s(values)
    n = revolutions * int(values["samples_per_revolution"])
    alpha = np.empty((n, 2))
    for i in range(n):
        stepper.advance(dt)
        alpha[i] = stepper.positions()
    tau = np.arange(1, n + 1) * dt * values["earth_rate"]
    return tau, alpha


def trajectory(values: Dict[str, Any], revolutions: int) -> Tuple[np.ndarray, np.ndarray]:
    """Noise-free ``(tau, alpha[n, 2])`` on the simulator's grid (cached: noise is added per seed)."""
    return _trajectory(values_key(values), revolutions)


@functools.lru_cache(maxsize=None)
def _cycle(key: Tuple):
    (stable,) = [c for c in exact.cycles(esg_params(dict(key))) if c.stable]
    return stable


def exact_cycle(values: Dict[str, Any]):
    return _cycle(values_key(values))


def noisy(alpha: np.ndarray, sigma: float, seed: int, quantum: float = 0.0) -> np.ndarray:
    out = alpha + sigma * np.random.default_rng(seed).standard_normal(alpha.shape)
    if quantum:
        out = quantum * np.round(out / quantum)
    return out


def predict(values, tau, alpha, **options):
    return predict_from_samples(values, tau, alpha[:, 0], alpha[:, 1], options)


def covers(interval, truth: float) -> bool:
    return interval is not None and interval[0] <= truth <= interval[1]


# -- acceptance: moscow_stable -------------------------------------------------
def test_exact_references():
    """The reference numbers the tests compare with, against test/reference.py (3 decimals)."""
    c = exact_cycle(scenario("moscow_stable"))
    assert c.mean_rho_deg == pytest.approx(MOSCOW_STABLE.mean_rho_deg, abs=5e-4)
    assert c.multiplier == pytest.approx(MOSCOW_STABLE.multiplier, abs=5e-4)


@pytest.mark.parametrize("seed", [11])
def test_noisy_moscow_stable_multiplier(seed):
    """Acceptance (issue 11): sigma = 1e-3 rad, 20 revolutions: within 0.05 of 0.774 (the
    single-crossing fit gave 6.07), and the 95% interval covers the exact cycle."""
    values = scenario("moscow_stable")
    truth = exact_cycle(values)
    tau, alpha = trajectory(values, 20)
    p = predict(values, tau, noisy(alpha, 1e-3, seed))
    print(json.dumps(p.to_json()))
    assert p.status == STATUS_OK, f"seed {seed}: {p.message}"
    assert abs(p.multiplier - 0.774) < 0.05, f"seed {seed}: multiplier {p.multiplier}"
    assert covers(p.multiplier_ci95, truth.multiplier), f"seed {seed}: {p.multiplier_ci95} vs {truth.multiplier}"
    assert covers(p.mean_rho_ci95_deg, truth.mean_rho_deg), f"seed {seed}: {p.mean_rho_ci95_deg}"
    # the noise estimate is the noise put in (rho's scatter is about alpha's here)
    assert 0.5e-3 < p.noise_rad < 2e-3
    assert p.revolutions_used == 18 and p.returns == 17


def test_interval_calibration_over_seeds():
    """20 seeds at sigma = 1e-3 rad: the 95% intervals cover the exact multiplier and mean
    at least 17 times (measured over 300 seeds while tuning: 95.7% and 97.7%)."""
    values = scenario("moscow_stable")
    truth = exact_cycle(values)
    tau, alpha = trajectory(values, 20)
    seeds = range(100, 120)
    hits_q, hits_mean, misses = 0, 0, []
    for seed in seeds:
        p = predict(values, tau, noisy(alpha, 1e-3, seed))
        q_ok = p.ok and covers(p.multiplier_ci95, truth.multiplier)
        mean_ok = p.ok and covers(p.mean_rho_ci95_deg, truth.mean_rho_deg)
        hits_q += q_ok
        hits_mean += mean_ok
        if not (q_ok and mean_ok):
            misses.append((seed, p.status, p.multiplier, p.multiplier_ci95, p.mean_rho_ci95_deg))
    assert hits_q >= 17, f"multiplier covered {hits_q}/20; misses (seed, ...): {misses}"
    assert hits_mean >= 17, f"mean rho covered {hits_mean}/20; misses (seed, ...): {misses}"


def test_clean_moscow_stable_is_as_good_as_the_exact_section_fit():
    """Noise-free: the section-crossing fit this prediction replaced (a linear return map fitted
    to the section values) was 1.4e-5 off in q and 5.3e-6 deg off in the mean after these 20 revolutions; this one
    was 4e-7 and 3e-7 deg."""
    values = scenario("moscow_stable")
    truth = exact_cycle(values)
    tau, alpha = trajectory(values, 20)
    p = predict(values, tau, alpha)
    assert p.status == STATUS_OK, p.message
    assert abs(p.multiplier - truth.multiplier) < 1e-5
    assert abs(p.mean_rho_deg - truth.mean_rho_deg) < 1e-5
    assert abs(p.section_rho_deg - truth.section_rho_deg) < 1e-3
    # the brief's bounds against the reference numbers
    assert abs(p.multiplier - 0.774) < 1e-3 and abs(p.mean_rho_deg - 38.347) < 0.01


def test_dropped_and_quantised_samples():
    """10% of the samples dropped at random and the angles quantised to 1e-4 rad on top of
    sigma = 1e-3: the same bounds, and the missing samples are counted."""
    values = scenario("moscow_stable")
    truth = exact_cycle(values)
    tau, alpha = trajectory(values, 20)
    seed = 7
    rng = np.random.default_rng(seed + 1000)
    keep = rng.random(len(tau)) >= 0.1
    a = noisy(alpha, 1e-3, seed, quantum=1e-4)[keep]
    pred = DataOnlyPredictor(values)
    for t, (a1, a2) in zip(tau[keep], a):
        pred.add(t, a1, a2)
    p = pred.prediction()
    assert p.status == STATUS_OK, f"seed {seed}: {p.message}"
    assert abs(p.multiplier - 0.774) < 0.05
    assert covers(p.multiplier_ci95, truth.multiplier), f"seed {seed}: {p.multiplier_ci95}"
    assert covers(p.mean_rho_ci95_deg, truth.mean_rho_deg), f"seed {seed}: {p.mean_rho_ci95_deg}"
    first = int(np.argmax(keep))  # drops before the first sample received cannot be seen
    assert pred.counters["missing_samples"] == int((~keep[first:]).sum())
    assert pred.counters["incomplete_revolutions"] == 0 and pred.counters["chain_breaks"] == 0


def test_quantisation_alone_on_a_converging_run():
    """Quantisation 1e-4 rad and no other noise: the scatter it leaves (~q/sqrt 12 per angle) is
    what the errors are made of; the interval covers."""
    values = scenario("moscow_stable")
    truth = exact_cycle(values)
    tau, alpha = trajectory(values, 20)
    p = predict(values, tau, 1e-4 * np.round(alpha / 1e-4))
    assert p.status == STATUS_OK, p.message
    assert covers(p.multiplier_ci95, truth.multiplier) and covers(p.mean_rho_ci95_deg, truth.mean_rho_deg)
    assert p.noise_rad == pytest.approx(1e-4 / math.sqrt(12.0), rel=0.5)


# -- never a confidently wrong number ------------------------------------------------
@pytest.mark.parametrize("sigma, seed", [(0.0, 0), (1e-4, 1), (1e-4, 2), (1e-4, 3)])
def test_realistic_drift_first_eight_revolutions(sigma, seed):
    """moscow_realistic (epsilon = 0.01), 8 revolutions from 60 deg: the cycle is 20 deg away
    and the map's curvature cannot be checked on 6 means: either an interval that covers
    38.183 deg, or not_enough_data (the single-crossing fit said 40.6 deg, 44.5 with noise)."""
    values = scenario("moscow_realistic")
    truth = exact_cycle(values)
    tau, alpha = trajectory(values, 8)
    p = predict(values, tau, noisy(alpha, sigma, seed))
    assert p.status in (STATUS_OK, STATUS_NOT_ENOUGH_DATA)
    if p.ok:
        assert covers(p.mean_rho_ci95_deg, truth.mean_rho_deg), f"seed {seed}: {p.mean_rho_ci95_deg}"
    else:
        assert p.multiplier is None and p.mean_rho_deg is None and p.message.startswith("not enough data")


def test_realistic_drift_resolved_after_sixty_revolutions():
    values = scenario("moscow_realistic")
    truth = exact_cycle(values)
    tau, alpha = trajectory(values, 60)
    seed = 5
    p = predict(values, tau, noisy(alpha, 1e-4, seed))
    assert p.status == STATUS_OK, f"seed {seed}: {p.message}"
    assert covers(p.multiplier_ci95, truth.multiplier), f"seed {seed}: {p.multiplier_ci95} vs {truth.multiplier}"
    assert covers(p.mean_rho_ci95_deg, truth.mean_rho_deg), f"seed {seed}: {p.mean_rho_ci95_deg}"
    assert p.mean_rho_ci95_deg[1] - p.mean_rho_ci95_deg[0] < 0.1


@pytest.mark.parametrize("revolutions", [3, 10])
def test_polar_base_with_six_torques(revolutions):
    """sigma = 1e-4 rad: after 3 revolutions (one complete between crossings) not_enough_data,
    never a number; after 10 the exact cycle (34.960 deg, q 0.807) inside the intervals."""
    values = scenario("moscow_stable", **SIX_TORQUES)
    truth = exact_cycle(values)
    tau, alpha = trajectory(values, 10)
    cut = revolutions * int(values["samples_per_revolution"])
    seed = 3
    p = predict(values, tau[:cut], noisy(alpha, 1e-4, seed)[:cut])
    if revolutions == 3:
        assert p.status == STATUS_NOT_ENOUGH_DATA and p.multiplier is None
        assert p.message == "not enough data: 1 complete revolutions, 6 needed"
    else:
        assert p.status == STATUS_OK, f"seed {seed}: {p.message}"
        assert covers(p.multiplier_ci95, truth.multiplier), f"seed {seed}: {p.multiplier_ci95}"
        assert covers(p.mean_rho_ci95_deg, truth.mean_rho_deg), f"seed {seed}: {p.mean_rho_ci95_deg}"


def test_on_the_cycle_the_multiplier_is_not_resolved():
    """Started on the cycle (section rho of the exact orbit at sigma = 0): the means carry no
    transient, only noise, so there is no multiplier to report."""
    base = scenario("moscow_stable")
    c = exact_cycle(base)
    values = scenario("moscow_stable", rho0_deg=c.section_rho_deg, sigma0_deg=0.0)
    tau, alpha = trajectory(values, 20)
    p = predict(values, tau, noisy(alpha, 1e-3, 4))
    assert p.status == STATUS_NOT_ENOUGH_DATA and p.multiplier is None
    assert "not resolved" in p.message or "signal below noise" in p.message, p.message


def test_the_map_fit_recovers_a_known_map():
    """fit_cycle on synthetic revolution means of a known map: R* = 0.6 rad, q = 0.7, c = 0.5."""
    rng = np.random.default_rng(21)
    star, q, c, se = 0.6, 0.7, 0.5, 1e-5
    x, revs = 0.9, []
    for n in range(25):
        revs.append(RevolutionSummary(0, n, 6.3 * n, 6.3 * (n + 1), x + se * rng.standard_normal(), se,
                                      math.nan, math.nan, 1e-3, 360))
        x = star + q * (x - star) + c * (x - star) ** 2
    p = fit_cycle(revs)
    assert p.status == STATUS_OK, p.message
    assert covers(p.multiplier_ci95, q) and abs(p.multiplier - q) < 0.01
    assert covers(p.mean_rho_ci95_deg, math.degrees(star))
    assert p.section_mu is None  # no section values given


# -- the incremental API ---------------------------------------------------------
def test_bad_samples_are_counted_not_raised():
    values = scenario("moscow_stable")
    tau, alpha = trajectory(values, 12)
    pred = DataOnlyPredictor(values)
    n = len(tau)
    for i in range(n):
        if i == 100:
            pred.add(tau[i], math.nan, alpha[i, 1])
            pred.add(tau[i], "x", alpha[i, 1])  # type: ignore[arg-type]
            pred.add(math.inf, alpha[i, 0], alpha[i, 1])
        pred.add(tau[i], alpha[i, 0], alpha[i, 1])
        if i == 200:
            pred.add(tau[i], alpha[i, 0], alpha[i, 1])  # duplicate stamp
            pred.add(tau[i - 5], alpha[i, 0], alpha[i, 1])  # out of order
    c = pred.counters
    assert (c["nan_samples"], c["invalid_samples"], c["out_of_order_samples"]) == (2, 1, 2)
    assert c["samples_used"] == n and c["samples_received"] == n + 5
    assert pred.prediction().ok


@pytest.mark.parametrize("hole_tau", [1.0, 3.0])
def test_holes(hole_tau):
    """A hole of a sixth of a revolution is bridged: the revolutions it touches have no
    mean and the map is fitted across them.  Half a revolution loses the phase: the
    fit starts again after it."""
    values = scenario("moscow_stable")
    truth = exact_cycle(values)
    tau, alpha = trajectory(values, 20)
    start = 8 * 2 * math.pi + 0.1  # over the section crossing that closes revolution 7
    hole = (tau > start) & (tau < start + hole_tau)
    pred = DataOnlyPredictor(values)
    seed = 12
    for t, (a1, a2) in zip(tau[~hole], noisy(alpha, 1e-3, seed)[~hole]):
        pred.add(t, a1, a2)
    p = pred.prediction()
    chains = {r.chain for r in pred.revolutions}
    if hole_tau < 2.0:
        assert pred.counters["chain_breaks"] == 0 and chains == {0}
        assert pred.counters["incomplete_revolutions"] == 2  # both sides of the crossing lost
        assert p.status == STATUS_OK, f"seed {seed}: {p.message}"
        # the acceptance bounds (coverage with this hole, measured over 100 seeds: 94%)
        assert abs(p.multiplier - truth.multiplier) < 0.05, f"seed {seed}: {p.multiplier}"
        assert abs(p.mean_rho_deg - truth.mean_rho_deg) < 0.05, f"seed {seed}: {p.mean_rho_deg}"
        assert p.revolutions_used == 16 and p.returns == 14
    else:
        assert pred.counters["chain_breaks"] == 1 and chains == {0, 1}
        assert p.revolutions_used == len([r for r in pred.revolutions if r.chain == 1 and r.complete])


def test_memory_is_bounded_and_json_has_the_keys():
    values = scenario("moscow_stable")
    tau, alpha = trajectory(values, 20)
    pred = DataOnlyPredictor(values, {"max_revolutions": 8, "tolerance_deg": 0.05})  # foreign names ignored
    longest = 0
    before = pred.prediction()
    assert before.status == STATUS_NOT_ENOUGH_DATA
    for t, (a1, a2) in zip(tau, alpha):
        pred.add(t, a1, a2)
        longest = max(longest, pred.buffered_samples)
    assert len(pred.revolutions) == 8
    assert longest < 1.3 * values["samples_per_revolution"]  # one revolution and two windows
    out = pred.prediction().to_json()
    assert set(out) >= {"status", "message", "multiplier", "multiplier_ci95", "section_mu", "section_rho_deg",
                        "mean_rho_deg", "mean_rho_ci95_deg", "returns", "revolutions_used"}
    json.dumps(out)
    assert out["status"] == STATUS_OK and out["revolutions_used"] == 8
    assert DataOnlyOptions.of({"max_revolutions": 8}).max_revolutions == 8


def test_summaries_match_the_incremental_path():
    """The array function is the incremental one fed in one go: the same summaries."""
    values = scenario("moscow_stable")
    tau, alpha = trajectory(values, 8)
    a = noisy(alpha, 1e-3, 9)
    revs, counters = summarize_revolutions(values, tau, a[:, 0], a[:, 1])
    pred = DataOnlyPredictor(values)
    for t, (a1, a2) in zip(tau, a):
        pred.add(t, a1, a2)
    assert pred.revolutions == revs and counters == pred.counters
    # revolutions last the full model's period, about 6.298 tau, not 2 pi
    assert all(abs((r.tau_end - r.tau_start) - 6.298) < 0.02 for r in revs)


def test_ten_times_the_noise():
    """sigma = 1e-2 rad (the single-crossing monitor never leaves CONVERGING there): a
    number within 0.05 of the multiplier with an interval covering it, or not_enough_data."""
    values = scenario("moscow_stable")
    truth = exact_cycle(values)
    tau, alpha = trajectory(values, 20)
    for seed in (31, 32, 33):
        p = predict(values, tau, noisy(alpha, 1e-2, seed))
        if p.ok:
            assert abs(p.multiplier - truth.multiplier) < 0.05, f"seed {seed}: {p.multiplier}"
            assert covers(p.multiplier_ci95, truth.multiplier), f"seed {seed}: {p.multiplier_ci95}"
        else:
            assert p.status == STATUS_NOT_ENOUGH_DATA and p.multiplier is None, f"seed {seed}"


def test_garbage_never_raises():
    """Angles that are pure noise, holes of every length, a jump back in time: counted, no
    exception, and no number (there is no cycle in them)."""
    rng = np.random.default_rng(41)
    values = scenario("moscow_stable")
    pred = DataOnlyPredictor(values)
    tau = np.cumsum(rng.exponential(2 * math.pi / 360 * 3, 20000))
    tau[15000:] -= 50.0  # time jumps back
    for t, a1, a2 in zip(tau, rng.uniform(-4, 4, len(tau)), rng.uniform(-1.6, 1.6, len(tau))):
        pred.add(t, a1, a2)
    p = pred.prediction()
    assert p.status == STATUS_NOT_ENOUGH_DATA and p.multiplier is None, p.message
    assert pred.counters["out_of_order_samples"] > 0 and pred.counters["fit_errors"] == 0
    assert pred.buffered_samples < 3 * 360  # the buffer stays bounded
