"""The sensor model (gyro_sim/model/sensor.py): statistics over seeded runs, reproducibility,
bit-identity with every term at zero, and the random drift torque's effect on the truth.

Statistical checks use bounds of 4.5 standard errors of the estimate (a false failure about once in
300,000 checks); every assertion message names the seed.
"""

from __future__ import annotations

import hashlib
import math
from typing import Any, Dict, List, Optional, Tuple

import numpy as np
import pytest

from gyro_sim.errors import ParamsError
from gyro_sim.model.sensor import DRIFT_TORQUES, SensedStepper, Sensor, sensor_active
from gyro_sim.model.stepper import make_stepper, sample_period_s
from gyro_sim.params import RUNTIME_PARAMS, SIM_PARAMS, load_params_file, resolve
from gyro_sim.resources import scenario_file

Z = 4.5


def _values(scenario: str = "moscow_stable", **overrides: Any) -> Dict[str, Any]:
    values = load_params_file(scenario_file(scenario))
    values.update(overrides)
    return resolve(values)


Run = Tuple[np.ndarray, List[Optional[Tuple[float, float]]]]


def _run(values: Dict[str, Any], n: int) -> Run:
    """``n`` samples: the truth (n x 2) and the measurements (None where dropped)."""
    sensed = SensedStepper(make_stepper(values), values)
    dt = sample_period_s(values)
    truth, measured = [], []
    for _ in range(n):
        sensed.advance(dt)
        truth.append(sensed.positions())
        measured.append(sensed.measurement())
    return np.array(truth), measured


def _errors(run: Run) -> np.ndarray:
    """Measurement minus truth at the samples that were not dropped (m x 2)."""
    truth, measured = run
    keep = [i for i, m in enumerate(measured) if m is not None]
    return np.array([measured[i] for i in keep]) - truth[keep]


# -- the parameter table ------------------------------------------------------------------------------------

def test_sensor_parameters_are_in_the_table_with_their_kinds_and_runtime_flags():
    specs = {s.name: s for s in SIM_PARAMS}
    assert specs["noise_sigma_rad"].kind == "double[]" and specs["noise_sigma_rad"].length == 2
    assert specs["bias_rad"].kind == "double[]" and specs["bias_rad"].length == 2
    assert specs["quantization_rad"].kind == "double"
    assert specs["drop_probability"].kind == "double" and specs["drop_probability"].max == 0.5
    assert specs["noise_seed"].kind == "integer" and specs["noise_seed"].read_only
    assert specs["publish_velocity"].kind == "bool" and specs["publish_velocity"].default is True
    assert specs["drift_noise_density"].models == ("esg",)
    for name in ("bias_random_walk", "bias_instability"):
        assert specs[name].kind == "double[]" and specs[name].length == 2 and specs[name].default == [0.0, 0.0]
    assert specs["bias_correlation_s"].kind == "double" and specs["bias_correlation_s"].min > 0.0
    # one source of truth: the runtime set is what the table does not mark read-only
    assert RUNTIME_PARAMS == {s.name for s in SIM_PARAMS if not s.read_only}
    assert {"noise_sigma_rad", "quantization_rad", "bias_rad", "drop_probability", "drift_noise_density",
            "bias_random_walk", "bias_instability", "bias_correlation_s",
            "publish_velocity", "m21", "real_time_factor", "k"} <= RUNTIME_PARAMS
    assert "noise_seed" not in RUNTIME_PARAMS and "latitude_deg" not in RUNTIME_PARAMS
    defaults = resolve({})
    assert not sensor_active(defaults)


@pytest.mark.parametrize("name,value,words", [
    ("noise_sigma_rad", [1e-3], "list of 2 numbers"),
    ("noise_sigma_rad", [-1e-3, 0.0], ">= 0"),
    ("bias_rad", [0.0, 0.2], "<= 0.1"),
    ("drop_probability", 0.6, "<= 0.5"),
    ("quantization_rad", -1e-5, ">= 0"),
    ("noise_seed", 1.5, "an integer"),
    ("publish_velocity", 1, "true or false"),
    ("drift_noise_density", float("nan"), "finite"),
    ("bias_random_walk", [-1e-7, 0.0], ">= 0"),
    ("bias_random_walk", [0.0, float("nan")], "finite"),
    ("bias_random_walk", [1e-7], "list of 2 numbers"),
    ("bias_random_walk", 1e-7, "list of 2 numbers"),
    ("bias_instability", [1e-5, -1e-5], ">= 0"),
    ("bias_instability", [float("nan"), 0.0], "finite"),
    ("bias_instability", [1e-5, 1e-5, 1e-5], "list of 2 numbers"),
    ("bias_correlation_s", 0.0, ">= 0.001"),
    ("bias_correlation_s", -3600.0, ">= 0.001"),
    ("bias_correlation_s", float("nan"), "finite"),
])
def test_bad_sensor_values_are_refused_with_the_reason(name, value, words):
    spec = {s.name: s for s in SIM_PARAMS}[name]
    reason = spec.check(value)
    assert reason is not None and name in reason and words in reason, reason


@pytest.mark.parametrize("correlation_s", [0.0, -1.0])
def test_a_gauss_markov_bias_without_a_positive_correlation_time_is_refused(correlation_s):
    """Refused wherever parameters come in (resolve serves the CLIs, the node's files, the campaigns)."""
    with pytest.raises(ParamsError, match=r"bias_correlation_s must be >= 0.001, got -?[01]\.0"):
        resolve({"bias_instability": [1e-5, 1e-5], "bias_correlation_s": correlation_s})


# -- every term at zero ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("scenario", ["moscow_stable", "gyrocompass_equator_17h"])
def test_with_every_term_at_zero_nothing_is_drawn_and_the_numbers_are_the_bare_steppers(scenario):
    values = _values(scenario, noise_seed=12345)
    bare, sensed = make_stepper(values), SensedStepper(make_stepper(values), values)
    rngs = (sensed.sensor._noise_rng, sensed.sensor._drop_rng, sensed._drift_rng, sensed.sensor._walk_rng,
            sensed.sensor._markov_rng)
    states = [g.bit_generator.state for g in rngs]
    dt = sample_period_s(values)
    assert not sensed.active
    for _ in range(2 * int(values["samples_per_revolution"])):
        bare.advance(dt)
        sensed.advance(dt)
        assert sensed.measurement() == bare.positions()  # ==: bit for bit
        assert sensed.positions() == bare.positions()
        assert sensed.velocities() == bare.velocities()
        assert sensed.spin_axis() == bare.spin_axis()
    assert sensed.calls == bare.calls
    assert [g.bit_generator.state for g in rngs] == states


def test_drift_noise_on_the_gyrocompass_draws_nothing_and_changes_nothing():
    """Seed 002's compass has no drift torques: the term is the gyroscope's only (models: esg)."""
    values = _values("gyrocompass_equator_17h", drift_noise_density=1e-4)
    assert not sensor_active(values)
    truth, measured = _run(values, 100)
    bare, _ = _run(_values("gyrocompass_equator_17h"), 100)
    assert np.array_equal(truth, bare) and [tuple(t) for t in truth] == measured


# -- reproducibility ------------------------------------------------------------------------------------------

OLD_TERMS = dict(noise_sigma_rad=[1e-4, 2e-4], quantization_rad=1e-5, bias_rad=[1e-4, -1e-4],
                 drop_probability=0.1, drift_noise_density=1e-7)
ALL_TERMS = dict(OLD_TERMS, bias_random_walk=[2e-7, 1e-7], bias_instability=[3e-5, 1e-5], bias_correlation_s=2e4)


def _digest(rows: Any) -> str:
    return hashlib.sha256(np.ascontiguousarray(rows, dtype=float).tobytes()).hexdigest()


def test_the_older_terms_give_the_samples_they_gave_before_the_wandering_biases_came():
    """Digests written with the sensor before bias_random_walk and bias_instability existed (same seed,
    every older term on): with the new terms at 0 the realisation is bit for bit the same.  The sensor alone
    on a made-up truth, and the drawn drift torques (neither depends on the integrator's last bits)."""
    sensor = Sensor(resolve(dict(OLD_TERMS, noise_seed=7)))
    measured = []
    for k in range(2000):
        m = sensor.measure((1e-3 * k, 0.5 - 2e-3 * k), 239.0)
        measured.append(m if m is not None else (math.nan, math.nan))
    assert _digest(measured) == "b6b1553db4d826aa33962fe9da931c6538a1c79b45ad94c68e51fc11b7f71b9e"
    values = _values("moscow_realistic_noisy", noise_seed=7, **OLD_TERMS)
    sensed = SensedStepper(make_stepper(values), values)
    torques = []
    for _ in range(200):
        sensed.advance(sample_period_s(values))
        torques.append([getattr(sensed.stepper.params, name) for name in DRIFT_TORQUES])
    assert _digest(torques) == "0973df6655f20877873b8ff7d1511c46495da0ade016aec70a8468b961acf93d"


def test_same_seed_and_parameters_give_the_same_samples_bit_for_bit():
    a = _run(_values(noise_seed=7, **ALL_TERMS), 720)
    b = _run(_values(noise_seed=7, **ALL_TERMS), 720)
    c = _run(_values(noise_seed=8, **ALL_TERMS), 720)
    assert np.array_equal(a[0], b[0]) and a[1] == b[1]
    assert not np.array_equal(a[0], c[0]) and a[1] != c[1]


def test_one_terms_setting_does_not_change_another_terms_realisation():
    """Separate streams: the noise on the samples kept is the same with dropouts as without."""
    seed = 21
    noisy = _run(_values(noise_seed=seed, noise_sigma_rad=[1e-3, 1e-3]), 2000)
    dropping = _run(_values(noise_seed=seed, noise_sigma_rad=[1e-3, 1e-3], drop_probability=0.3), 2000)
    kept = [i for i, m in enumerate(dropping[1]) if m is not None]
    assert 0 < len(kept) < 2000
    assert [dropping[1][i] for i in kept] == [noisy[1][i] for i in kept], f"seed {seed}"
    assert np.array_equal(noisy[0], dropping[0])  # measurement terms never touch the truth


# -- statistics of the measurement terms --------------------------------------------------------------------

SEEDS = (1, 2, 3)
N = 6000


@pytest.mark.parametrize("seed", SEEDS)
def test_white_noise_and_bias_have_the_configured_mean_and_spread(seed):
    sigma, bias = np.array([1e-3, 3e-4]), np.array([5e-4, -2e-4])
    err = _errors(_run(_values(noise_seed=seed, noise_sigma_rad=list(sigma), bias_rad=list(bias)), N))
    assert err.shape == (N, 2)
    mean, sd = err.mean(axis=0), err.std(axis=0, ddof=1)
    assert np.all(np.abs(mean - bias) <= Z * sigma / math.sqrt(N)), f"seed {seed}: mean {mean}, bias {bias}"
    # the sample sd of N normals has a standard error of sigma / sqrt(2 (N - 1))
    assert np.all(np.abs(sd - sigma) <= Z * sigma / math.sqrt(2 * (N - 1))), f"seed {seed}: sd {sd}"
    # white: independent between angles and from one sample to the next
    z = (err - mean) / sd
    r_angles = float(np.mean(z[:, 0] * z[:, 1]))
    r_lag = [float(np.mean(z[1:, i] * z[:-1, i])) for i in range(2)]
    assert abs(r_angles) <= Z / math.sqrt(N) and max(map(abs, r_lag)) <= Z / math.sqrt(N), \
        f"seed {seed}: correlations {r_angles}, {r_lag}"


@pytest.mark.parametrize("seed", SEEDS)
def test_quantisation_rounds_to_the_grid_with_a_uniform_error(seed):
    q = 1e-4
    run = _run(_values(noise_seed=seed, quantization_rad=q), N)
    measured = np.array(run[1])
    steps = measured / q
    assert np.allclose(steps, np.round(steps), rtol=0.0, atol=1e-6), "not on the grid"
    err = _errors(run)
    assert np.max(np.abs(err)) <= q / 2 * (1 + 1e-9)
    # uniform on [-q/2, q/2]: sd q / sqrt(12); the sample variance's relative standard error is
    # sqrt((kurtosis - 1) / N) = sqrt(0.8 / N)
    sd_u = q / math.sqrt(12.0)
    mean, var = err.mean(axis=0), err.var(axis=0, ddof=1)
    assert np.all(np.abs(mean) <= Z * sd_u / math.sqrt(N)), f"seed {seed}: mean {mean}"
    assert np.all(np.abs(var / sd_u ** 2 - 1.0) <= Z * math.sqrt(0.8 / N)), f"seed {seed}: var {var}"
    # nothing random is drawn for quantisation alone: the seed does not matter
    other = _run(_values(noise_seed=seed + 100, quantization_rad=q), 50)
    assert other[1] == run[1][:50]


def test_quantisation_acts_on_the_noisy_biased_reading():
    seed, q, sigma, bias = 4, 2e-5, 1e-4, 3e-5
    err = _errors(_run(_values(noise_seed=seed, quantization_rad=q, noise_sigma_rad=[sigma, sigma],
                               bias_rad=[bias, bias]), N))
    sd = math.sqrt(sigma ** 2 + q ** 2 / 12.0)  # Sheppard: the rounding adds q^2/12 when sigma >> q
    assert np.all(np.abs(err.mean(axis=0) - bias) <= Z * sd / math.sqrt(N)), f"seed {seed}"
    assert np.all(np.abs(err.std(axis=0, ddof=1) - sd) <= Z * sd / math.sqrt(2 * (N - 1))), f"seed {seed}"


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("p", [0.05, 0.3])
def test_dropouts_happen_with_the_configured_probability_independently(seed, p):
    run = _run(_values(noise_seed=seed, drop_probability=p), N)
    dropped = np.array([m is None for m in run[1]])
    rate = dropped.mean()
    assert abs(rate - p) <= Z * math.sqrt(p * (1 - p) / N), f"seed {seed}: {rate} dropped, p = {p}"
    # independent: a drop after a drop is as likely as after a kept sample
    after_drop = dropped[1:][dropped[:-1]].mean()
    assert abs(after_drop - p) <= Z * math.sqrt(p * (1 - p) / dropped[:-1].sum()), f"seed {seed}"
    assert np.all(_errors(run) == 0.0)  # the samples kept are the truth


def test_runtime_changes_of_the_levels_act_from_the_next_sample():
    values = _values(noise_seed=5)
    sensed = SensedStepper(make_stepper(values), values)
    dt = sample_period_s(values)
    sensed.advance(dt)
    assert sensed.measurement() == sensed.positions()
    sensed.set_values({"bias_rad": [1e-3, -1e-3]})
    assert sensed.active
    sensed.advance(dt)
    t, m = sensed.positions(), sensed.measurement()
    assert m == (t[0] + 1e-3, t[1] - 1e-3)
    sensed.set_values({"bias_rad": [0.0, 0.0]})
    sensed.advance(dt)
    assert sensed.measurement() == sensed.positions() and not sensed.active


def test_a_sensor_alone_measures_the_angles_it_is_given():
    sensor = Sensor(resolve({"bias_rad": [0.01, 0.02], "quantization_rad": 0.001}))
    # 1.0104 -> 1010 steps, 0.0176 -> 18 steps; a reading is a whole number of steps times the step
    assert sensor.measure((1.0004, -0.0024), 239.0) == (1010 * 0.001, 18 * 0.001)


# -- the wandering biases ------------------------------------------------------------------------------------

def _biases(values: Dict[str, Any], dts: np.ndarray) -> np.ndarray:
    """The sensor alone on a zero truth, one sample per interval of ``dts`` (s): its readings (n x 2)."""
    sensor = Sensor(values)
    return np.array([sensor.measure((0.0, 0.0), float(dt)) for dt in dts])


@pytest.mark.parametrize("seed", SEEDS)
def test_the_random_walk_bias_has_increments_of_variance_density_squared_dt(seed):
    """b(t + dt) - b(t) = N sqrt(dt) w: the increments over intervals of 60 s and 240 s, scaled by sqrt(dt),
    have variance N^2, independently of each other; the walk starts at 0 (first sample: one step)."""
    density = np.array([2e-7, 5e-8])
    n = 20000
    dts = np.where(np.arange(n) % 2 == 0, 60.0, 240.0)
    b = _biases(resolve({"noise_seed": seed, "bias_random_walk": list(density)}), dts)
    steps = np.diff(np.vstack([np.zeros(2), b]), axis=0) / np.sqrt(dts)[:, None]
    var = np.mean(steps ** 2, axis=0)  # mean zero by construction: the mean of n squared normals
    assert np.all(np.abs(var / density ** 2 - 1.0) <= Z * math.sqrt(2.0 / n)), f"seed {seed}: {var}"
    for dt in (60.0, 240.0):
        part = steps[dts == dt]
        assert np.all(np.abs(np.mean(part ** 2, axis=0) / density ** 2 - 1.0) <= Z * math.sqrt(2.0 / len(part))), \
            f"seed {seed}, dt {dt}"
    z = steps / density
    r_lag = [float(np.mean(z[1:, i] * z[:-1, i])) for i in range(2)]
    assert max(map(abs, r_lag)) <= Z / math.sqrt(n) and abs(float(np.mean(z[:, 0] * z[:, 1]))) <= Z / math.sqrt(n)


def test_the_random_walk_is_drawn_from_its_own_stream_beside_the_white_noise():
    """The walk comes from stream 3 of the seed, two normals per sample; the white noise is the same with it."""
    seed, density, sigma = 31, [3e-7, 1e-7], [1e-4, 1e-4]
    values = _values(noise_seed=seed, noise_sigma_rad=sigma)
    white = _run(values, 500)
    walking = _run(dict(values, bias_random_walk=density), 500)
    assert np.array_equal(white[0], walking[0])  # the truth is untouched
    dt = sample_period_s(values)
    z = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(3,)))).standard_normal((500, 2))
    walk = np.cumsum(np.array(density) * math.sqrt(dt) * z, axis=0)
    assert np.allclose(np.array(walking[1]) - np.array(white[1]), walk, rtol=0.0, atol=1e-15), f"seed {seed}"


@pytest.mark.parametrize("seed", SEEDS)
def test_the_gauss_markov_bias_has_variance_s_squared_and_lag_correlation_exp_minus_dt_over_t(seed):
    """Exact discretisation: stationary, variance s^2, correlation exp(-dt/T) over whatever interval (60 s and
    240 s alternate here).  An AR(1) of coefficient phi: the sample variance's relative standard error is
    sqrt(2 (1 + phi^2) / ((1 - phi^2) n)), a lag correlation r's about sqrt((1 - r^2) / n)."""
    s, corr_s, n = np.array([1e-4, 3e-5]), 1500.0, 40000
    dts = np.where(np.arange(n) % 2 == 0, 60.0, 240.0)
    g = _biases(resolve({"noise_seed": seed, "bias_instability": list(s), "bias_correlation_s": corr_s}), dts) / s
    phi = math.exp(-150.0 / corr_s)  # the mean interval: a bound for the variance's error
    se_var = math.sqrt(2.0 * (1.0 + phi ** 2) / ((1.0 - phi ** 2) * n))
    var = np.mean(g ** 2, axis=0)
    assert np.all(np.abs(var - 1.0) <= Z * se_var), f"seed {seed}: variance / s^2 = {var}"
    for dt in (60.0, 240.0):
        # g[k] follows g[k - 1] after dts[k]
        k = np.arange(1, n)[dts[1:] == dt]
        r = np.mean(g[k] * g[k - 1], axis=0) / var
        want = math.exp(-dt / corr_s)
        assert np.all(np.abs(r - want) <= Z * se_var * want + Z * math.sqrt((1 - want ** 2) / len(k))), \
            f"seed {seed}, dt {dt}: r = {r}, want {want}"


def test_the_gauss_markov_bias_starts_stationary():
    """The first sample over many seeds: variance s^2 already (no transient from 0)."""
    s, runs = 2e-5, 3000
    values = resolve({"bias_instability": [s, s], "bias_correlation_s": 1e5})
    first = np.array([Sensor(dict(values, noise_seed=seed)).measure((0.0, 0.0), 10.0) for seed in range(runs)]) / s
    var = np.mean(first ** 2, axis=0)
    assert np.all(np.abs(var - 1.0) <= Z * math.sqrt(2.0 / runs)), f"seeds 0..{runs - 1}: {var}"


def test_runtime_changes_of_the_wandering_biases_act_from_the_next_sample():
    values = _values(noise_seed=9)
    sensed = SensedStepper(make_stepper(values), values)
    dt = sample_period_s(values)

    def error() -> Tuple[float, float]:
        t, m = sensed.positions(), sensed.measurement()
        return m[0] - t[0], m[1] - t[1]

    sensed.advance(dt)
    assert sensed.measurement() == sensed.positions()
    sensed.set_values({"bias_random_walk": [1e-6, 0.0]})
    assert sensed.active
    walked = []
    for _ in range(20):
        sensed.advance(dt)
        walked.append(error())
    assert walked[0][0] != 0.0 and all(e[1] == 0.0 for e in walked) and len({e[0] for e in walked}) == 20
    sensed.set_values({"bias_random_walk": [2e-6, 0.0]})  # a new density continues the walk from where it is
    sensed.advance(dt)
    assert abs(error()[0] - walked[-1][0]) < 5 * 2e-6 * math.sqrt(dt)
    sensed.set_values({"bias_random_walk": [0.0, 0.0]})  # off: its bias is gone
    sensed.advance(dt)
    assert sensed.measurement() == sensed.positions() and not sensed.active
    sensed.set_values({"bias_instability": [0.0, 1e-4], "bias_correlation_s": 1e7})
    sensed.advance(dt)
    first = error()
    assert first[0] == 0.0 and first[1] != 0.0 and sensed.active
    sensed.set_values({"bias_instability": [0.0, 2e-4]})  # a new level rescales the same process
    sensed.advance(dt)
    assert abs(error()[1] / (2.0 * first[1]) - 1.0) < 0.05
    sensed.set_values({"bias_correlation_s": 1e-3})  # no memory left: a fresh draw of sd 2e-4 each sample
    sensed.advance(dt)
    assert abs(error()[1]) < Z * 2e-4 and sensed.sensor._markov is not None
    sensed.set_values({"bias_instability": [0.0, 0.0]})
    sensed.advance(dt)
    assert sensed.measurement() == sensed.positions() and sensed.sensor._markov is None


# -- the random drift torque ---------------------------------------------------------------------------------

def test_the_drawn_drift_torques_have_variance_density_over_dtau():
    """Each interval's torque, read back from the stepper: N(nominal, D / dtau), independent per torque."""
    seed, density, n = 11, 1e-6, 4000
    values = _values(noise_seed=seed, drift_noise_density=density, samples_per_revolution=90)
    sensed = SensedStepper(make_stepper(values), values)
    dt = sample_period_s(values)
    dtau = dt * values["earth_rate"]
    w = []
    for _ in range(n):
        sensed.advance(dt)
        params = sensed.stepper.params
        w.append([getattr(params, name) - values[name] for name in DRIFT_TORQUES])
    w = np.array(w)
    sd = math.sqrt(density / dtau)
    assert np.all(np.abs(w.mean(axis=0)) <= Z * sd / math.sqrt(n)), f"seed {seed}"
    assert np.all(np.abs(w.std(axis=0, ddof=1) / sd - 1.0) <= Z / math.sqrt(2 * (n - 1))), f"seed {seed}"
    c = np.corrcoef(w.T)
    assert np.max(np.abs(c - np.eye(4))) <= Z / math.sqrt(n), f"seed {seed}: {c}"
    # the nominal torques are the parameters, and come back when the term is switched off
    assert sensed.values["m21"] == values["m21"]
    sensed.set_values({"drift_noise_density": 0.0})
    sensed.advance(dt)
    assert [getattr(sensed.stepper.params, name) for name in DRIFT_TORQUES] == [values[k] for k in DRIFT_TORQUES]


def _response(values: Dict[str, Any], n: int, h: float = 1e-6) -> np.ndarray:
    """d alpha(T) / d(integral of torque j over interval i), T = n intervals: (n x 4 x 2), by finite
    differences on the bare stepper (a torque m_j + h held over interval i alone)."""
    dt = sample_period_s(values)
    dtau = dt * values["earth_rate"]

    def final(i: Optional[int], j: Optional[str]) -> np.ndarray:
        stepper = make_stepper(values)
        for k in range(n):
            if k == i:
                stepper.set_values({j: values[j] + h})
            elif i is not None and k == i + 1:
                stepper.set_values({j: values[j]})
            stepper.advance(dt)
        return np.array(stepper.positions())

    base = final(None, None)
    return np.array([[(final(i, j) - base) / (h * dtau) for j in DRIFT_TORQUES] for i in range(n)])


@pytest.mark.parametrize("horizon", [9, 36])
def test_the_random_drift_torque_moves_the_truth_with_the_predicted_variance(horizon):
    """Linear response: alpha(T) - alpha_nominal(T) = sum_ij r_ij W_ij with W_ij, the torque's integral
    over interval i, of variance D dtau; so Var = D dtau sum_ij r_ij^2, which grows with T as the
    response accumulates.  Checked over seeds against r from finite differences (36 samples per
    revolution; horizons of a quarter and of one revolution)."""
    density, runs = 1e-8, 300
    values = _values(samples_per_revolution=36)
    dtau = sample_period_s(values) * values["earth_rate"]
    r = _response(values, horizon)
    predicted = density * dtau * np.sum(r ** 2, axis=(0, 1))
    nominal, _ = _run(values, horizon)
    dev = np.array([_run(dict(values, noise_seed=seed, drift_noise_density=density), horizon)[0][-1] - nominal[-1]
                    for seed in range(runs)])
    var = np.mean(dev ** 2, axis=0)  # the mean deviation is zero (linear in zero-mean torques)
    # the mean of `runs` squared normals: relative standard error sqrt(2 / runs)
    assert np.all(np.abs(var / predicted - 1.0) <= Z * math.sqrt(2.0 / runs)), \
        f"seeds 0..{runs - 1}: variance {var}, predicted {predicted}"
    assert np.all(np.abs(dev.mean(axis=0)) <= Z * np.sqrt(predicted / runs))
    print(f"T = {horizon} samples: Var(alpha1, alpha2) = {var} rad^2, predicted {predicted}")


def test_a_double_array_as_rclpy_hands_it_over_is_accepted():
    """A runtime set through the parameter service arrives as array('d'), not a list."""
    import array

    spec = {s.name: s for s in SIM_PARAMS}["noise_sigma_rad"]
    assert spec.check(array.array("d", [1e-3, 1e-3])) is None
    assert spec.coerce(array.array("d", [1e-3, 2e-3])) == [1e-3, 2e-3]
    assert "list of 2" in spec.check(array.array("d", [1e-3]))
