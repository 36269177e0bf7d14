"""gyro_monitor.residual_noise: the Allan deviation of residual series and the IEEE noise terms fitted to it.

The deviation's expectations are checked numerically (white noise: W^2 / m; the simulator's random-walk
bias: N^2 tau0 (2 m^2 + 1) / (6 m)); the fitted terms are calibrated over fixed seeds on the issue's case
(white noise 1e-4 rad sampled every 239 s, 1080 samples: 3 revolutions, with and without a walk of
1.9e-7 rad/sqrt(s) drawn by gyro_sim's sensor); the sampling cases, the JSON and the refusals.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.optimize import nnls

from gyro_monitor.noise_likelihood import LR95, nonnegative_quadratic_minimum, profile_interval
from gyro_monitor.residual_noise import (
    FILL_MAX_SAMPLES,
    _basis,
    _fit,
    allan_variances,
    noise_key_values,
    noise_terms_text,
    residual_noise,
    sampled_stretches,
    terms_basis,
)
from gyro_sim.model.sensor import Sensor
from gyro_sim.params import resolve

TAU0, N_SAMPLES, SIGMA, WALK = 239.0, 1080, 1e-4, 1.9e-7
T = np.arange(1, N_SAMPLES + 1) * TAU0


def _sensor_series(seed: int, n: int = N_SAMPLES, **levels) -> np.ndarray:
    """What gyro_sim's sensor adds to a zero truth, one sample every TAU0 (n x 2)."""
    sensor = Sensor(resolve(dict(levels, noise_seed=seed)))
    return np.array([sensor.measure((0.0, 0.0), TAU0) for _ in range(n)])


# -- the bounded steps ----------------------------------------------------------------------------------
@pytest.mark.parametrize("columns", [1, 2, 3])
def test_the_bounded_step_is_scipys_non_negative_least_squares(columns):
    """The fit's step, the minimum over z >= 0 of a quadratic, on weighted least-squares problems of the
    fit's size (10 rows) whose solutions are active on every subset of the columns: scipy's nnls agrees."""
    rng = np.random.default_rng(columns)
    active = set()
    for _ in range(200):
        x = rng.uniform(0.0, 1.0, (10, columns))
        y = x @ rng.normal(0.0, 1.0, columns) + rng.normal(0.0, 0.1, 10)
        w = rng.uniform(0.5, 2.0, 10)
        xw = x.T * w
        z = nonnegative_quadratic_minimum(xw @ x, xw @ y)
        root = np.sqrt(w)
        expected = nnls(x * root[:, None], y * root)[0]
        np.testing.assert_allclose(z, expected, rtol=1e-9, atol=1e-12)
        active.add(tuple(z > 0.0))
    assert len(active) == 2 ** columns  # every pattern of bounds held and free was met


def test_the_bounded_step_refuses_a_quadratic_without_a_minimum():
    """An indefinite quadratic (Newton's step far from the likelihood's minimum) is refused: None."""
    assert nonnegative_quadratic_minimum(np.array([[1.0, 0.0], [0.0, -1.0]]), np.array([1.0, 1.0])) is None
    assert nonnegative_quadratic_minimum(np.array([[-2.0]]), np.array([1.0])) is None


# -- the deviation's expectations -----------------------------------------------------------------------

def test_the_allan_variance_of_white_noise_is_its_variance_over_m():
    """White angle noise of sd W: sigma^2(m tau0) = W^2 / m (the mean over seeds, within 4.5 standard
    errors of that mean)."""
    rng = np.random.default_rng(5)
    runs = np.array([allan_variances([SIGMA * rng.standard_normal(512)], TAU0).avar for _ in range(200)])
    m = allan_variances([np.zeros(512) + 1.0], TAU0).m
    want = SIGMA ** 2 * _basis(m, TAU0)[:, 0]
    mean, se = runs.mean(axis=0), runs.std(axis=0, ddof=1) / math.sqrt(len(runs))
    assert np.all(np.abs(mean - want) <= 4.5 * se), (mean / want, se / want)
    assert np.allclose(want, SIGMA ** 2 / m)


def test_the_allan_variance_of_the_simulators_random_walk_bias_has_the_exact_discrete_form():
    """A walk b_{k+1} = b_k + N sqrt(tau0) w, as gyro_sim's sensor draws it: sigma^2 = N^2 tau0 (2 m^2 + 1)
    / (6 m), which is N^2 tau / 3 for m >> 1 (IEEE Std 952's rate-random-walk slope, +1/2 in deviation)."""
    runs = np.array([allan_variances([_sensor_series(seed, 256, bias_random_walk=[WALK, 0.0])[:, 0]], TAU0).avar
                     for seed in range(150)])
    m = allan_variances([np.ones(256)], TAU0).m
    want = WALK ** 2 * _basis(m, TAU0)[:, 1]
    mean, se = runs.mean(axis=0), runs.std(axis=0, ddof=1) / math.sqrt(len(runs))
    assert np.all(np.abs(mean - want) <= 4.5 * se), (mean / want, se / want)
    assert want[-1] == pytest.approx(WALK ** 2 * m[-1] * TAU0 / 3.0, rel=1e-4)


# -- calibration on the issue's case -----------------------------------------------------------------------

SEEDS = range(8)


def test_on_white_noise_the_white_term_is_sigma_and_no_walk_is_reported():
    for seed in SEEDS:
        y = _sensor_series(seed, noise_sigma_rad=[SIGMA, 2 * SIGMA])
        result = residual_noise(T, y)
        assert result.sampling == "even" and result.tau0_s == TAU0
        for angle, sigma in enumerate((SIGMA, 2 * SIGMA)):
            terms = result.noise_terms[angle]
            assert abs(terms.white_rad.value / sigma - 1.0) <= 0.25, f"seed {seed}, angle {angle}: {terms}"
            lo, hi = terms.white_rad.ci95
            assert lo < terms.white_rad.value < hi
            walk = terms.bias_random_walk_rad_per_sqrt_s.value
            assert walk is None or walk < WALK / 3.0, f"seed {seed}, angle {angle}: {walk}"


def test_on_white_noise_with_the_simulators_random_walk_bias_the_walk_term_is_within_a_factor_3():
    hits = []
    for seed in SEEDS:
        y = _sensor_series(seed, noise_sigma_rad=[SIGMA, SIGMA], bias_random_walk=[WALK, 0.0])
        result = residual_noise(T, y)
        walk = result.noise_terms[0].bias_random_walk_rad_per_sqrt_s
        hits.append(walk.value is not None and WALK / 3.0 < walk.value < 3.0 * WALK)
        if walk.value is not None:
            assert walk.ci95[0] > 0.0 and walk.ci95[0] < walk.value < walk.ci95[1]
        else:
            assert walk.ci95[0] == 0.0 and walk.ci95[1] > 0.0
        # the other angle has no walk
        other = result.noise_terms[1].bias_random_walk_rad_per_sqrt_s.value
        assert other is None or other < WALK / 3.0, f"seed {seed}: {other}"
        assert abs(result.noise_terms[0].white_rad.value / SIGMA - 1.0) <= 0.25, f"seed {seed}"
    assert sum(hits) >= 6, hits


@pytest.mark.parametrize("levels", [dict(noise_sigma_rad=[SIGMA, SIGMA]),
                                    dict(noise_sigma_rad=[SIGMA, SIGMA], bias_random_walk=[WALK, WALK]),
                                    dict(noise_sigma_rad=[SIGMA, SIGMA], bias_instability=[SIGMA, SIGMA],
                                         bias_correlation_s=5000.0)], ids=["white", "walk", "instability"])
def test_each_end_of_a_profile_interval_is_where_the_likelihood_ratio_crosses_3_84(levels):
    """The interval's ends are the points where twice the profile's rise above the minimum is chi^2_1's
    95% point: below it 0.1% inside each end, above it 0.1% outside (each profile point fitted from a cold
    start here, not from the neighbouring solutions the interval's search starts from)."""
    ends = 0
    for seed in range(3):
        r = _sensor_series(seed, **levels)[:, 0]
        variances = allan_variances([r], TAU0)
        lik, best, c = _fit(variances, terms_basis(variances.m, TAU0))
        for j in range(3):
            lo, hi, stat = profile_interval(lik, j, best, c)

            def ratio(value, j=j):
                return 2.0 * (lik.best((j, value))[0] - best)

            assert stat == pytest.approx(ratio(0.0), rel=1e-9)
            assert lo <= c[j] <= hi
            if lo > 0.0:
                assert ratio(lo * 1.001) < LR95 < ratio(lo * 0.999), (seed, j, lo)
                ends += 1
            else:
                assert stat <= LR95 or c[j] == 0.0
            if math.isfinite(hi):
                assert ratio(hi * 0.999) < LR95 < ratio(hi * 1.001), (seed, j, hi)
                ends += 1
    assert ends >= 9  # every kind of end was tried: at least the white term's two and an upper one per term


def test_the_deviations_95_percent_interval_brackets_it_and_widens_at_long_tau():
    adev = residual_noise(T, _sensor_series(3, noise_sigma_rad=[SIGMA, SIGMA])).residual_adev[0]
    assert adev.tau_s == tuple(TAU0 * 2.0 ** i for i in range(len(adev.tau_s))) and len(adev.tau_s) == 10
    lo, dev, hi = map(np.array, (adev.ci95_low_rad, adev.adev_rad, adev.ci95_high_rad))
    assert np.all(lo < dev) and np.all(dev < hi)
    assert np.all(np.diff(np.log(hi / lo)) > 0.0)  # fewer degrees of freedom at longer tau
    # white noise: the deviation falls as 1 / sqrt(m) (within the interval of each point)
    want = SIGMA / np.sqrt(np.array(adev.tau_s) / TAU0)
    assert np.mean((lo <= want) & (want <= hi)) >= 0.8


def test_quantisation_is_reported_beside_the_white_term_not_fitted():
    q = 2e-4
    y = _sensor_series(4, noise_sigma_rad=[SIGMA, SIGMA], quantization_rad=q)
    terms = residual_noise(T, y, quantization_rad=q).noise_terms[0]
    assert terms.quantization_part_rad == q / math.sqrt(12.0)
    # the white term holds both: sqrt(sigma^2 + q^2 / 12) (Sheppard), within the calibration's 25%
    assert abs(terms.white_rad.value / math.hypot(SIGMA, q / math.sqrt(12.0)) - 1.0) <= 0.25
    assert residual_noise(T, y).noise_terms[0].quantization_part_rad is None


# -- sampling ----------------------------------------------------------------------------------------------

def test_sampling_even_stretches_and_resampled():
    t = np.arange(100) * 10.0
    assert sampled_stretches(t)[:2] == (10.0, "even")
    gap = np.concatenate([t[:40], t[60:]])  # 19 missing samples: a gap that splits
    tau0, sampling, parts = sampled_stretches(gap)
    assert (tau0, sampling) == (10.0, "stretches") and [len(p.index) for p in parts] == [40, 40]
    short = np.delete(t, [10, 11, 50])  # dropouts of at most FILL_MAX_SAMPLES samples are filled
    assert FILL_MAX_SAMPLES >= 2
    tau0, sampling, parts = sampled_stretches(short)
    assert sampling == "resampled" and len(parts) == 1 and len(parts[0].values(np.arange(97.0))) == 100
    jitter = t + np.random.default_rng(1).uniform(-3.0, 3.0, 100)
    tau0, sampling, parts = sampled_stretches(jitter)
    assert sampling == "resampled" and sum(len(p.index) for p in parts) <= 100


def test_a_filled_dropout_is_the_mean_of_its_neighbours_and_kept_samples_are_their_own():
    t = np.delete(np.arange(10) * 5.0, [4])
    r = np.arange(9.0) ** 2
    _tau0, _sampling, (part,) = sampled_stretches(t)
    values = part.values(r)
    assert values[4] == 0.5 * (r[3] + r[4]) and list(np.delete(values, 4)) == list(r)


def test_no_second_difference_spans_a_long_gap():
    """A jump of the residuals across a long gap changes nothing: the stretches are analysed apart."""
    rng = np.random.default_rng(2)
    t = np.concatenate([np.arange(300), np.arange(400, 700)]) * TAU0
    y = SIGMA * rng.standard_normal(600)
    jumped = y + np.where(np.arange(600) >= 300, 1e-2, 0.0)
    a, b = residual_noise(t, y), residual_noise(t, jumped)
    assert a.sampling == "stretches"
    assert np.allclose(a.residual_adev[0].adev_rad, b.residual_adev[0].adev_rad, rtol=1e-9, atol=0.0)
    assert a.noise_terms[0].white_rad.value == pytest.approx(b.noise_terms[0].white_rad.value, rel=1e-6)


def test_too_few_samples_give_a_deviation_but_no_terms():
    result = residual_noise(T[:12], SIGMA * np.random.default_rng(3).standard_normal(12))
    assert len(result.residual_adev[0].tau_s) == 3  # m = 1, 2, 4
    terms = result.noise_terms[0].to_json()
    assert all(terms[key] is None for key in terms)


# -- the output --------------------------------------------------------------------------------------------

def test_to_json_gives_the_issues_keys_per_angle():
    y = _sensor_series(6, noise_sigma_rad=[SIGMA, SIGMA])
    out = json.loads(json.dumps(residual_noise(T, y, quantization_rad=0.0).to_json(), allow_nan=False))
    assert set(out) == {"residual_adev", "noise_terms"}
    assert len(out["residual_adev"]) == len(out["noise_terms"]) == 2
    for adev, terms in zip(out["residual_adev"], out["noise_terms"]):
        assert set(adev) == {"tau_s", "adev_rad", "ci95_low_rad", "ci95_high_rad", "sampling"}
        assert adev["sampling"] == "even" and len({len(v) for k, v in adev.items() if k != "sampling"}) == 1
        assert set(terms) == {"white_rad", "white_rad_ci95", "quantization_part_rad",
                              "bias_random_walk_rad_per_sqrt_s", "bias_random_walk_rad_per_sqrt_s_ci95",
                              "bias_instability_rad", "bias_instability_rad_ci95"}
        assert terms["quantization_part_rad"] == 0.0
        # a null term: null, with the interval from 0 to its upper bound
        assert terms["bias_random_walk_rad_per_sqrt_s"] is None
        assert terms["bias_random_walk_rad_per_sqrt_s_ci95"][0] == 0.0


def test_diagnostics_keys_and_table_text_of_the_terms():
    """/diagnostics: flat keys with units, a null term without a value; the table: one line per run."""
    terms = residual_noise(T, _sensor_series(6, noise_sigma_rad=[SIGMA, SIGMA])).to_json()["noise_terms"]
    kv = noise_key_values(terms, "fitted_residual")
    for i in (1, 2):
        assert kv[f"fitted_residual{i}_white_rad"] == terms[i - 1]["white_rad"]
        assert kv[f"fitted_residual{i}_white_rad_ci95_low"] == terms[i - 1]["white_rad_ci95"][0]
        assert f"fitted_residual{i}_bias_random_walk_rad_per_sqrt_s" not in kv  # null
        assert kv[f"fitted_residual{i}_bias_random_walk_rad_per_sqrt_s_ci95_low"] == 0.0
    text = noise_terms_text(terms)
    assert text.startswith(f"alpha1: white {terms[0]['white_rad']:.3g} [")
    assert "walk null (< " in text and "rad/sqrt(s)" in text and "; alpha2: " in text


@pytest.mark.parametrize("t,r,q,words", [
    ([0.0, 1.0, 1.0, 2.0], [0.0] * 4, None, "sample times must increase; they do not after sample 1"),
    ([0.0, 1.0, math.nan], [0.0] * 3, None, "sample times must be finite"),
    ([0.0], [0.0], None, "need at least 2 sample times, got 1"),
    ([0.0, 1.0, 2.0], [0.0] * 2, None, "one value per sample time (3), got shape (2, 1)"),
    ([0.0, 1.0, 2.0], [0.0, math.inf, 0.0], None, "residuals_rad must be finite"),
    ([0.0, 1.0, 2.0], [0.0] * 3, -1e-5, "quantization_rad must be a finite number >= 0, got -1e-05"),
])
def test_bad_input_is_refused_with_the_reason(t, r, q, words):
    with pytest.raises(ValueError) as err:
        residual_noise(t, r, quantization_rad=q)
    assert words in str(err.value)
