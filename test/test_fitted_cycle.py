"""The fitted cycle: the full model fitted to noisy gimbal angles, and its 95% interval.

Truth comes from the simulator's own integrator (``make_stepper`` then
``advance`` per sample) and its exact cycle from
:func:`gyro_sim.theory.exact.cycles`; noise from ``numpy.random.default_rng``
with the seed in every assert message.  Reference cycles (full model, mean
rho): polar m21 = m22 = 0.1, 38.347 deg; polar m21 = m22 = 0.01, 38.183 deg;
equatorial m21 = 0.1, m22 = -0.1, mc1 = -0.1, 36.386 deg.
"""

from __future__ import annotations

import functools
import math
from dataclasses import replace
from typing import Any, Dict, Optional, Tuple

import numpy as np
import pytest
from reference import EQUATORIAL_FIG2_4, MOSCOW_REALISTIC, MOSCOW_STABLE
from support import scenario

from gyro_monitor import cycle_fit as fc
from gyro_monitor.verdict import Z95
from gyro_sim.model.esg import EsgParams, EsgRhs, k_from_alpha
from gyro_sim.model.stepper import esg_params, make_stepper, sample_period_s
from gyro_sim.theory import exact

SIX_TORQUES = dict(m11=0.02, m12=-0.015, m21=0.04, m22=0.05, mc1=0.01, mc2=-0.012)
EQUATORIAL = dict(base="equatorial", m21=0.1, m22=-0.1, mc1=-0.1)
CUSTOM_SIX = dict(base="custom", base_rpy_deg=[20.0, 30.0, 40.0], **SIX_TORQUES)


@functools.lru_cache(maxsize=None)
def _truth(key: Tuple[Tuple[str, Any], ...], revolutions: float) -> Tuple[np.ndarray, np.ndarray]:
    values = dict(key)
    values["base_rpy_deg"] = list(values["base_rpy_deg"])
    stepper = make_stepper(values)
    dt = sample_period_s(values)
    n = int(round(revolutions * values["samples_per_revolution"]))
    alpha = np.empty((n, 2))
    for i in range(n):
        stepper.advance(dt)
        alpha[i] = stepper.positions()
    tau = (np.arange(n) + 1) * dt * values["earth_rate"]
    return tau, alpha


def truth(values: Dict[str, Any], revolutions: float) -> Tuple[np.ndarray, np.ndarray]:
    """Sample times (tau) and noise-free angles of the simulator's own integrator."""
    key = tuple(sorted((k, tuple(v) if isinstance(v, list) else v) for k, v in values.items()))
    return _truth(key, revolutions)


def exact_cycle(values: Dict[str, Any]):
    (cycle,) = [c for c in exact.cycles(esg_params(values)) if c.stable]
    return cycle


def measure(alpha: np.ndarray, seed: int, sigma: float = 0.0, quantum: float = 0.0,
            bias: Tuple[float, float] = (0.0, 0.0), drop: float = 0.0) -> Tuple[np.ndarray, np.ndarray]:
    """What a rig reports: bias, white noise, quantisation, and a keep-mask for dropped samples."""
    rng = np.random.default_rng(seed)
    y = alpha + np.asarray(bias) + sigma * rng.standard_normal(alpha.shape)
    if quantum:
        y = np.round(y / quantum) * quantum
    keep = rng.random(len(alpha)) >= drop
    return y, keep


def fit(nominal: Dict[str, Any], tau: np.ndarray, y: np.ndarray, keep: Optional[np.ndarray] = None,
        options: Optional[Dict[str, Any]] = None) -> fc.FittedCycle:
    fitter = fc.CycleFitter(nominal, options or {})
    for i in range(len(tau)):
        if keep is None or keep[i]:
            fitter.add(tau[i], y[i, 0], y[i, 1])
    return fitter.refit()


def off_nominal(values: Dict[str, Any], factor: float) -> Dict[str, Any]:
    """The torques of ``values`` scaled by ``factor``, alternately up and down."""
    out = dict(values)
    for i, name in enumerate(fc.TORQUES):
        out[name] = values[name] * (factor if i % 2 == 0 else 2.0 - factor)
    return out


def check_bounds(result: fc.FittedCycle, truth_deg: float, half_width_max: float, seed: int) -> None:
    what = f"seed {seed}: {result.status} {result.message}; rho {result.mean_rho_deg} ci {result.ci95_deg}"
    assert result.status == "ok", what
    assert abs(result.mean_rho_deg - truth_deg) <= 0.05, f"{what}; truth {truth_deg}"
    assert result.half_width_deg <= half_width_max, what


# -- the model the fit integrates ------------------------------------------------
@pytest.mark.parametrize("torques", [dict(m21=0.1, m22=0.1), EQUATORIAL, SIX_TORQUES,
                                     CUSTOM_SIX],
                         ids=["polar", "equatorial", "six", "custom"])
def test_spin_rate_is_the_simulators(torques):
    p = EsgParams(**torques)
    rng = np.random.default_rng(5)
    k = rng.standard_normal((3, 50))
    k /= np.linalg.norm(k, axis=0)
    w = fc.spin_rate_fn(p, [getattr(p, t) for t in fc.TORQUES])(k)
    ref = np.array([EsgRhs(p).spin_rate(*col) for col in k.T]).T
    assert np.max(np.abs(w - ref)) < 1e-15


@pytest.mark.parametrize("name, extra", [("moscow_stable", {}), ("moscow_stable", EQUATORIAL),
                                         ("moscow_stable", CUSTOM_SIX)],
                         ids=["polar", "equatorial", "custom-near-lock"])
def test_model_matches_the_simulators_integrator(name, extra):
    """The fit's coarse-step integrator with dense output, against the simulator's, over 10 revolutions
    (the custom case passes 3.2 deg from gimbal lock with body torques on)."""
    values = scenario(name, **extra)
    tau, alpha = truth(values, 10)
    p = esg_params(values)
    k0 = np.array(k_from_alpha(*alpha[0]))[:, None]
    states = fc.model_run(p, [getattr(p, t) for t in fc.TORQUES], k0, tau[0], tau[-1]).at(tau)[:, :, 0]
    a1 = np.arctan2(-states[:, 1], states[:, 2])
    a1 += 2 * np.pi * np.round((alpha[:, 0] - a1) / (2 * np.pi))
    a2 = np.arctan2(states[:, 0], np.hypot(states[:, 1], states[:, 2]))
    err = max(np.max(np.abs(a1 - alpha[:, 0])), np.max(np.abs(a2 - alpha[:, 1])))
    assert err < 1e-8, err


@pytest.mark.parametrize("torques, names", [(EQUATORIAL, ("m22", "mc1")), (CUSTOM_SIX, ("mc2",))],
                         ids=["equatorial", "custom"])
def test_cycle_gradient_matches_differences_of_exact_cycles(torques, names):
    """The one-pass complex-step gradient against central differences through exact.cycles."""
    p = EsgParams(**{k: tuple(v) if isinstance(v, list) else v for k, v in torques.items()})
    (cycle,) = [c for c in exact.cycles(p) if c.stable]
    grad, multiplier = fc.cycle_gradient(p, cycle, names)
    assert multiplier == pytest.approx(cycle.multiplier, abs=1e-7)
    step = 1e-4
    for j, name in enumerate(names):
        up = [c for c in exact.cycles(replace(p, **{name: getattr(p, name) + step})) if c.stable][0]
        down = [c for c in exact.cycles(replace(p, **{name: getattr(p, name) - step})) if c.stable][0]
        d_rho = (up.mean_rho_deg - down.mean_rho_deg) / (2 * step)
        d_mult = (up.multiplier - down.multiplier) / (2 * step)
        assert grad[0, j] == pytest.approx(d_rho, rel=1e-4), name
        assert grad[1, j] == pytest.approx(d_mult, rel=1e-4), name


# -- acceptance ---------------------------------------------------------------------
CASES = [
    pytest.param("moscow_stable", {}, 1e-3, 0.05, id="stable-sigma1e-3"),
    pytest.param("moscow_realistic", {}, 1e-4, 0.1, id="realistic-sigma1e-4"),
    pytest.param("moscow_stable", EQUATORIAL, 1e-4, 0.05, id="equatorial-mc1-sigma1e-4"),
    pytest.param("moscow_stable", SIX_TORQUES, 1e-4, 0.05, id="polar-six-torques-sigma1e-4"),
    pytest.param("moscow_stable", CUSTOM_SIX, 1e-4, 0.05, id="custom-six-torques-sigma1e-4"),
]


@pytest.mark.parametrize("name, extra, sigma, half_width_max", CASES)
def test_three_revolutions_find_the_cycle(name, extra, sigma, half_width_max):
    values = scenario(name, **extra)
    tau, alpha = truth(values, 3)
    seed = 11
    y, _ = measure(alpha, seed, sigma=sigma)
    result = fit(values, tau, y)
    check_bounds(result, exact_cycle(values).mean_rho_deg, half_width_max, seed)
    assert result.noise_rad == pytest.approx(sigma, rel=0.1)
    assert result.fixed_torques == ()
    assert 2.9 < result.revolutions_used <= 3.0


def test_reference_cycles():
    """The truths used above are the full-model cycles (not first order)."""
    assert exact_cycle(scenario("moscow_stable")).mean_rho_deg == pytest.approx(MOSCOW_STABLE.mean_rho_deg, abs=5e-4)
    realistic = exact_cycle(scenario("moscow_realistic"))
    assert realistic.mean_rho_deg == pytest.approx(MOSCOW_REALISTIC.mean_rho_deg, abs=5e-4)
    equatorial = exact_cycle(scenario("moscow_stable", **EQUATORIAL))
    assert equatorial.mean_rho_deg == pytest.approx(EQUATORIAL_FIG2_4.mean_rho_deg, abs=5e-4)


def test_interval_is_calibrated_over_20_seeds():
    values = scenario("moscow_stable")
    tau, alpha = truth(values, 3)
    cycle = exact_cycle(values)
    rho_in = mult_in = 0
    misses = []
    for seed in range(100, 120):
        y, _ = measure(alpha, seed, sigma=1e-3)
        r = fit(values, tau, y)
        assert r.status == "ok", f"seed {seed}: {r.message}"
        if r.ci95_deg[0] <= cycle.mean_rho_deg <= r.ci95_deg[1]:
            rho_in += 1
        else:
            misses.append((seed, r.mean_rho_deg, r.half_width_deg))
        mult_in += r.multiplier_ci95[0] <= cycle.multiplier <= r.multiplier_ci95[1]
    assert rho_in >= 17, f"mean rho: {rho_in}/20 intervals cover {cycle.mean_rho_deg}; misses {misses}"
    assert mult_in >= 17, f"multiplier: {mult_in}/20 intervals cover {cycle.multiplier}"


def test_quantisation_alone():
    values = scenario("moscow_stable")
    tau, alpha = truth(values, 3)
    y, _ = measure(alpha, 0, quantum=1e-4)
    result = fit(values, tau, y)
    check_bounds(result, exact_cycle(values).mean_rho_deg, 0.05, 0)
    # uniform rounding error: sd = q / sqrt(12)
    assert result.noise_rad == pytest.approx(1e-4 / math.sqrt(12.0), rel=0.1)


def test_bias_is_identified():
    values = scenario("moscow_stable")
    tau, alpha = truth(values, 3)
    bias = (1e-3, 1e-3)
    seed = 3
    y, _ = measure(alpha, seed, sigma=1e-3, bias=bias)
    result = fit(values, tau, y)
    # 0.06, not 0.05: this white-noise fit is one of the about 1 in 6 whose walk is kept (walk_cov.NULL_Z = 1 sd),
    # with a wider interval (0.055 deg)
    check_bounds(result, exact_cycle(values).mean_rho_deg, 0.06, seed)
    for i in range(2):
        assert abs(result.bias_rad[i] - bias[i]) <= Z95 * result.bias_sd_rad[i], (seed, i, result.bias_rad)


@pytest.mark.parametrize("name, extra, sigma", [("moscow_stable", {}, 1e-3),
                                                ("moscow_stable", SIX_TORQUES, 1e-4)], ids=["stable", "six"])
def test_nominal_torques_30_percent_off(name, extra, sigma):
    values = scenario(name, **extra)
    tau, alpha = truth(values, 3)
    seed = 21
    y, _ = measure(alpha, seed, sigma=sigma)
    result = fit(off_nominal(values, 1.3), tau, y)
    check_bounds(result, exact_cycle(values).mean_rho_deg, 0.05, seed)
    for name_ in fc.TORQUES:  # the fit, not the nominal values, is the answer
        assert abs(result.torques[name_] - values[name_]) <= 5 * result.torques_sd[name_], name_


def test_dropped_samples_nan_and_bias_together():
    values = scenario("moscow_stable")
    tau, alpha = truth(values, 3)
    seed = 8
    y, keep = measure(alpha, seed, sigma=1e-3, bias=(-5e-4, 2e-4), drop=0.2)
    y[::97, 0] = np.nan
    result = fit(values, tau, y, keep)
    check_bounds(result, exact_cycle(values).mean_rho_deg, 0.05, seed)
    assert result.samples_skipped == int(np.count_nonzero(keep[::97]))
    assert result.samples_used == int(np.count_nonzero(keep)) - result.samples_skipped


def test_realistic_with_the_body_torques_held():
    """At epsilon = 0.01 the body torques, nearly confounded with the biases on a polar base,
    dominate the interval: held at their (true, zero) nominal values it is 2.5 times narrower."""
    values = scenario("moscow_realistic")
    tau, alpha = truth(values, 3)
    seed = 8
    y, _ = measure(alpha, seed, sigma=1e-4)
    free = fit(values, tau, y)
    fitter = fc.CycleFitter(values, fixed_torques=("mc1", "mc2"))
    for i in range(len(tau)):
        fitter.add(tau[i], y[i, 0], y[i, 1])
    held = fitter.refit()
    truth_deg = exact_cycle(values).mean_rho_deg
    check_bounds(held, truth_deg, 0.05, seed)
    assert held.fixed_torques == ("mc1", "mc2") and held.torques_sd["mc1"] == 0.0
    assert "held at nominal by request: mc1, mc2" in held.message
    assert free.status == "ok" and free.fixed_torques == ()
    assert held.half_width_deg < 0.5 * free.half_width_deg


def test_too_little_data_gives_no_number():
    values = scenario("moscow_stable")
    tau, alpha = truth(values, 3)
    y, _ = measure(alpha, 0, sigma=1e-3)
    result = fit(values, tau[:20], y[:20])
    assert result.status == "not_enough_data"
    assert "20 samples" in result.message
    out = result.to_json()
    for key in ("mean_rho_deg", "ci95_deg", "multiplier", "multiplier_ci95", "bias_rad", "noise_rad",
                "eta_revolutions"):
        assert out[key] is None, key
    empty = fc.CycleFitter(values).refit()
    assert empty.status == "not_enough_data" and empty.samples_used == 0


def test_data_the_model_cannot_describe_fail():
    """Angles from another latitude: correlated residuals, status failed, no number."""
    values = scenario("moscow_stable")
    tau, alpha = truth(scenario("moscow_stable", latitude_deg=20.0), 3)
    y, _ = measure(alpha, 1, sigma=1e-4)
    result = fit(values, tau, y)
    assert result.status == "failed", result
    assert "the residuals are correlated (lag-1 autocorrelation 1.00 > 0.8)" in result.message, result.message
    assert result.mean_rho_deg is None and result.to_json()["ci95_deg"] is None


def test_no_stable_cycle():
    """Seed 000 Fig. 2 curve 1 (equatorial, m21 = m22 = mc1 = 0.1) has no cycle."""
    values = scenario("equatorial_fig2_1")
    assert exact.cycles(esg_params(values)) == []
    tau, alpha = truth(values, 2)
    y, _ = measure(alpha, 2, sigma=1e-4)
    result = fit(values, tau, y)
    assert result.status == "no_cycle", result
    assert result.mean_rho_deg is None and result.ci95_deg is None
    assert result.torques["mc1"] == pytest.approx(0.1, abs=5 * result.torques_sd["mc1"])


def test_unidentifiable_torques_are_held_and_named():
    """At the celestial pole with no torque (polar base) a torque's effect on the angles is, to first
    order, a bias plus a change of the initial angles (seed 000 section 8: the centre moves): none is
    identifiable, all are held at nominal, and there is no cycle to report."""
    values = scenario("moscow_stable", rho0_deg=0.0, m21=0.0, m22=0.0)
    tau, alpha = truth(values, 2)
    y, _ = measure(alpha, 0, sigma=1e-4)
    result = fit(values, tau, y)
    assert result.fixed_torques == fc.TORQUES
    assert all(result.torques_sd[t] == 0.0 for t in fc.TORQUES)
    assert result.status == "no_cycle" and result.mean_rho_deg is None


def test_json_keys_and_eta():
    values = scenario("moscow_stable")
    tau, alpha = truth(values, 3)
    y, _ = measure(alpha, 4, sigma=1e-3)
    out = fit(values, tau, y, options={"tolerance_deg": 0.05}).to_json()
    for key in ("mean_rho_deg", "ci95_deg", "multiplier", "multiplier_ci95", "torques", "torques_sd",
                "bias_rad", "noise_rad", "revolutions_used", "eta_revolutions", "status", "message"):
        assert key in out, key
    assert set(out["torques"]) == set(fc.TORQUES) == set(out["torques_sd"])
    assert len(out["ci95_deg"]) == 2 and len(out["bias_rad"]) == 2
    # started at rho = 60 deg: after three revolutions still far, closing by the multiplier
    distance = abs(out["rho_now_deg"] - out["mean_rho_deg"])
    assert distance > 1.0
    assert out["eta_revolutions"] == pytest.approx(math.log(0.05 / distance) / math.log(out["multiplier"]))
    assert fc.eta_revolutions(0.01, 0.05, 0.8) == 0.0
    assert fc.eta_revolutions(1.0, 0.05, 1.2) is None


def test_eta_comes_true():
    """The ETA after three revolutions against the revolution at which the truth's mean rho over
    one period gets within tolerance_deg of the cycle."""
    values = scenario("moscow_stable")
    tau, alpha = truth(values, 30)
    cycle = exact_cycle(values)
    per_rev = int(values["samples_per_revolution"])
    n = 3 * per_rev
    y, _ = measure(alpha[:n], 4, sigma=1e-3)
    result = fit(values, tau[:n], y, options={"tolerance_deg": 0.05})
    params = esg_params(values)
    for k in range(4, 31):
        m = k * per_rev
        recent = tau[:m] >= tau[m - 1] - cycle.period_tau
        mean = fc.mean_rho_deg(params, tau[:m][recent], alpha[:m, 0][recent], alpha[:m, 1][recent])
        if abs(mean - cycle.mean_rho_deg) <= 0.05:
            break
    else:
        pytest.fail("the truth never came within 0.05 deg in 30 revolutions")
    assert abs(result.eta_revolutions - (k - 3)) <= 2.0, (result.eta_revolutions, k)


def test_deterministic():
    values = scenario("moscow_stable")
    tau, alpha = truth(values, 2)
    y, _ = measure(alpha, 6, sigma=1e-3)
    assert fit(values, tau, y).to_json() == fit(values, tau, y).to_json()


def test_refit_once_per_revolution_with_a_bounded_window():
    """Warm refits each revolution agree with a cold fit of the same window; the window caps the data."""
    values = scenario("moscow_stable")
    tau, alpha = truth(values, 4)
    y, _ = measure(alpha, 9, sigma=1e-3)
    options = {"window_revolutions": 2.5}
    fitter = fc.CycleFitter(values, options)
    per_rev = int(values["samples_per_revolution"])
    results = []
    for i in range(len(tau)):
        fitter.add(tau[i], y[i, 0], y[i, 1])
        if (i + 1) % per_rev == 0:
            results.append(fitter.refit())
    assert [r.status for r in results] == ["ok"] * 4
    last = results[-1]
    assert 2.49 < last.revolutions_used <= 2.5
    window = tau >= tau[-1] - 2.5 * 2 * np.pi
    cold = fit(values, tau[window], y[window], options=options)
    assert abs(cold.mean_rho_deg - last.mean_rho_deg) < 0.05 * last.half_width_deg
    fitter.reset()
    assert fitter.samples == 0 and fitter.refit().status == "not_enough_data"


def test_bad_input_never_raises():
    values = scenario("moscow_stable")
    fitter = fc.CycleFitter(values)
    for sample in [(float("nan"), 0.0, 0.0), (1.0, float("inf"), 0.0), ("x", 0.0, 0.0), (1.0, 0.1, 0.1),
                   (0.5, 0.1, 0.1), (1.0, 0.1, 0.1)]:
        fitter.add(*sample)
    assert fitter.samples == 1 and fitter.skipped == 5
    rng = np.random.default_rng(12)
    for i in range(400):  # noise with no gyroscope in it
        fitter.add(2.0 + i * 0.02, *rng.uniform(-1.0, 1.0, 2))
    assert fitter.refit().status in ("failed", "not_enough_data", "no_cycle")
    with pytest.raises(ValueError, match="option window_revolutions must be a positive number"):
        fc.CycleFitter(values, {"window_revolutions": 0})
    with pytest.raises(ValueError, match="lack 'latitude_deg'"):
        fc.CycleFitter({"base": "polar"})
    with pytest.raises(ValueError, match="fixed_torques: unknown torque"):
        fc.CycleFitter(values, fixed_torques=("m13",))
