"""The monitor's gyrocompass estimator, fed real GyrocompassStepper runs; and the three scenarios.

Reference: the theory's attractor (separatrices at the equator, integration
elsewhere; tested in test_gyrocompass_theory.py).  Tolerance: the
estimator's own default, 0.05 deg held for 3 sidereal days.
"""

from __future__ import annotations

import json
import math

import pytest
from support import scenario

from gyro_monitor.compass_estimator import GyrocompassEstimator
from gyro_monitor.estimators import make_estimator
from gyro_monitor.verdict import OK, WARN
from gyro_sim.errors import ParamsError
from gyro_sim.model.gyrocompass import GyrocompassStepper
from gyro_sim.model.stepper import make_stepper, sample_period_s
from gyro_sim.params import resolve
from gyro_sim.resources import scenario_file
from gyro_sim.theory.compass_equilibria import period_north_s, prediction_dict

W = 7.292115e-5
EQUATOR = {"model": "gyrocompass", "latitude_deg": 0.0, "k": 0.5 * W, "h": W, "samples_per_revolution": 96}


def run(values, options=None, revolutions=None, stop_at_convergence=False):
    """Stepper + estimator on the sample grid, as the node pair would; returns (estimator, states seen)."""
    stepper = make_stepper(values)
    est = make_estimator(values, options or {})
    assert isinstance(est, GyrocompassEstimator)
    dt = sample_period_s(values)
    n_total = int((revolutions or values["revolutions"]) * values["samples_per_revolution"])
    est.update(1, stepper.positions())  # never a zero stamp
    states = [est.verdict().state]
    for n in range(1, n_total + 1):
        stepper.advance(dt)
        est.update(1 + round(n * dt * 1e9), stepper.positions())
        state = est.verdict().state
        if state != states[-1]:
            states.append(state)
        if stop_at_convergence and est.verdict().converged:
            break
    return est, states


@pytest.mark.parametrize("alpha0_deg,beta0_deg,expected", [
    (125.0, 30.0, "south"), (115.0, 30.0, "north"),      # either side of alpha = +120 deg
    (-125.0, -40.0, "south"), (-115.0, -40.0, "north"),  # either side of alpha = -120 deg
])
def test_runs_from_both_sides_of_the_separatrix(alpha0_deg, beta0_deg, expected):
    values = resolve({**EQUATOR, "alpha0_deg": alpha0_deg, "beta0_deg": beta0_deg})
    est, states = run(values, revolutions=10)
    v = est.verdict()
    assert states[0] == "SETTLING" and states[-1] == "CONVERGED" and "HOLDING" in states
    assert v.converged and v.values["attractor"] == expected
    assert v.values["distance_deg"] < 0.05
    assert v.values["held_revolutions"] >= 3.0
    # T = 19.5 h > T' = 16.9 h: the configuration lets the compass settle south, whichever way this run went
    assert v.level == WARN and "the compass can settle south" in v.message
    assert v.message.startswith(f"converged to {expected} (")
    assert est.predicted["end_state"]["name"] == expected


def test_states_in_order_and_instantaneous_distance():
    values = resolve({**EQUATOR, "alpha0_deg": 150.0, "beta0_deg": 20.0})
    est = GyrocompassEstimator(values, {})
    v = est.verdict()
    assert v.state == "WAITING" and not v.converged and math.isnan(est.instantaneous_deg())
    stepper = GyrocompassStepper(values)
    est.update(10, stepper.positions())
    # start (150, 20) deg, attractor south (180, 0): the angle between the two axes
    s = (math.cos(math.radians(20)) * math.cos(math.radians(30)))
    assert est.instantaneous_deg() == pytest.approx(math.degrees(math.acos(s)), abs=1e-9)
    assert est.verdict().state == "SETTLING"
    assert est.summary()["rho_mean_deg"] is None  # less than one revolution so far


def test_normal_compass_settles_north_with_level_ok():
    values = resolve({"model": "gyrocompass", "latitude_deg": 55.8, "period_north_s": 5064.0, "h": 1.2407e-3,
                      "alpha0_deg": 170.0, "beta0_deg": 0.0, "samples_per_revolution": 1000})
    est, states = run(values, revolutions=4)
    v = est.verdict()
    assert v.state == "CONVERGED" and v.level == OK and v.values["attractor"] == "north"
    assert "south" not in v.message


def test_summary_keys_and_json():
    values = resolve({**EQUATOR, "alpha0_deg": 150.0, "beta0_deg": 20.0})
    est, _ = run(values, revolutions=7)
    s = est.summary()
    json.dumps(s, allow_nan=False)
    assert {"verdict", "converged", "revolutions", "rho_mean_deg", "predicted", "attractor",
            "distance_deg", "bad_samples", "duplicate_stamps", "resets"} <= set(s)
    assert s["verdict"] == "CONVERGED" and s["converged"] is True and s["attractor"] == "south"
    assert s["revolutions"] == pytest.approx(7.0, abs=1e-9)
    # mean distance over the last full revolution, all of it inside the tolerance
    assert 0.0 <= s["rho_mean_deg"] < 0.05
    assert s["predicted"] == prediction_dict(values)


def test_options_change_tolerance_and_hold():
    values = resolve({**EQUATOR, "alpha0_deg": 150.0, "beta0_deg": 20.0})
    strict, _ = run(values, {"tolerance_deg": 1e-6, "hold_revolutions": 1}, revolutions=5)
    loose, _ = run(values, {"tolerance_deg": 5.0, "hold_revolutions": 1}, revolutions=3)
    assert not strict.verdict().converged  # 1e-6 deg is not reached within 5 days (decay 0.5 w)
    assert loose.verdict().converged
    assert loose.verdict().values["tolerance_deg"] == 5.0 and loose.verdict().values["hold_revolutions"] == 1.0


@pytest.mark.parametrize("options,match", [
    # the monitor's parameter table checks them, with the same words as the node's refusal
    ({"tolerance_deg": 0.0}, r"^tolerance_deg must be >= 1e-09, got 0.0$"),
    ({"tolerance_deg": math.nan}, r"^tolerance_deg must be finite, got nan$"),
    ({"hold_revolutions": "three"}, r"^hold_revolutions must be an integer, got str 'three'$"),
])
def test_bad_options_refused(options, match):
    with pytest.raises(ParamsError, match=match):
        GyrocompassEstimator(resolve(dict(EQUATOR)), options)


def test_bad_data_is_counted_never_raised():
    values = resolve({**EQUATOR, "alpha0_deg": 150.0, "beta0_deg": 20.0})
    est = GyrocompassEstimator(values, {})
    est.update(100, (2.6, 0.3))
    for bad in ((math.nan, 0.0), (0.0, math.inf), (0.1,), None, ("a", "b"), (0.0, 2.0)):
        est.update(200, bad)
    for bad_stamp in (math.nan, "200", 200.5, True, math.inf):
        est.update(bad_stamp, (2.6, 0.3))
    est.update(100, (2.6, 0.3))  # duplicate stamp
    v = est.verdict()
    assert v.values["bad_samples"] == 11 and v.values["duplicate_stamps"] == 1 and v.values["resets"] == 0
    assert v.values["samples"] == 1
    est.update(300, (2.6, 0.3))
    assert est.verdict().values["samples"] == 2


def test_time_going_backwards_is_a_reset():
    values = resolve({**EQUATOR, "alpha0_deg": 150.0, "beta0_deg": 20.0})
    est, _ = run(values, revolutions=7)
    assert est.verdict().converged
    # a new run from the north basin, stamps restart
    est.update(5, (0.3, 0.1))
    v = est.verdict()
    assert v.values["resets"] == 1 and not v.converged and v.state == "SETTLING"
    assert v.values["attractor"] == "north" and v.values["revolutions"] == 0.0
    assert est.summary()["rho_mean_deg"] is None


def test_attractor_switches_when_the_state_is_captured_by_another_equilibrium():
    """A runtime change of k or h can move the compass to another basin: once the state is inside
    the capture radius of a different stable equilibrium the estimator follows it."""
    values = resolve({**EQUATOR, "alpha0_deg": 10.0, "beta0_deg": 0.0})
    est = GyrocompassEstimator(values, {})
    est.update(1, (0.2, 0.0))
    assert est.verdict().values["attractor"] == "north"
    est.update(2, (math.pi - 1e-3, 1e-3))
    v = est.verdict()
    assert v.values["attractor"] == "south" and v.values["distance_deg"] < 0.1


def test_no_attractor_when_undamped():
    """h = 0: north and south are centres, nothing settles; the verdict says so with WARN."""
    values = resolve({"model": "gyrocompass", "latitude_deg": 30.0, "k": 3 * W, "h": 0.0})
    est, _ = run(values, revolutions=1)
    v = est.verdict()
    assert v.state == "NO_ATTRACTOR" and v.level == WARN and not v.converged
    assert "no asymptotically stable equilibrium" in v.message
    assert math.isnan(est.instantaneous_deg())
    json.dumps(est.summary(), allow_nan=False)


def test_warn_says_when_the_seed_criterion_disagrees():
    """45 deg: T > T' yet south is unstable there; the WARN message says both."""
    values = resolve({"model": "gyrocompass", "latitude_deg": 45.0, "k": 0.3 * W, "h": 0.2 * W,
                      "alpha0_deg": 170.0, "beta0_deg": -30.0})
    est = GyrocompassEstimator(values, {})
    est.update(1, (math.radians(170.0), math.radians(-30.0)))
    v = est.verdict()
    assert v.level == WARN
    assert "the compass can settle south by seed 002's criterion, but at this latitude the south " \
           "equilibrium is unstable" in v.message


# -- the scenarios -----------------------------------------------------------

SCENARIOS = {
    # name: (equilibria, end state, level)
    "gyrocompass_equator_17h": (4, "south", WARN),
    "gyrocompass_normal": (2, "north", OK),
    "gyrocompass_latitude_15": (4, "south", WARN),
}


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_scenario_runs_to_its_predicted_end(name):
    n_eq, end, level = SCENARIOS[name]
    values = scenario(name)
    assert values["model"] == "gyrocompass"
    pred = prediction_dict(values)
    assert len(pred["equilibria"]) == n_eq and pred["end_state"]["name"] == end
    # sampling resolves the motion: at least 40 samples per period about north
    assert period_north_s(GyrocompassStepper(values).params) / sample_period_s(values) >= 40
    est, states = run(values)
    v = est.verdict()
    assert v.state == "CONVERGED" and v.values["attractor"] == end and v.level == level
    assert values["revolutions"] * values["samples_per_revolution"] <= 5000  # a few thousand samples
    assert (v.values["attractor_alpha_deg"], v.values["attractor_beta_deg"]) == pytest.approx(
        (pred["end_state"]["alpha_deg"], pred["end_state"]["beta_deg"]), abs=1e-12)


def test_scenario_headers_state_the_numbers():
    """The comment headers quote the theory; keep them true."""
    text = scenario_file("gyrocompass_equator_17h").read_text()
    assert "T about north = 19 h 32.5 min" in text and "T' = sqrt(2) pi / w = 16 h 55.5 min" in text
    text = scenario_file("gyrocompass_latitude_15").read_text()
    pred = prediction_dict(scenario("gyrocompass_latitude_15"))
    for e in pred["equilibria"]:
        assert f"({e['alpha_deg']:.2f}, {e['beta_deg']:.2f})" in text
    text = scenario_file("gyrocompass_normal").read_text()
    north = prediction_dict(scenario("gyrocompass_normal"))["equilibria"][0]
    assert f"NORTH at ({north['alpha_deg']:.3f}, {north['beta_deg']:.3f}) deg" in text


def test_hold_state_machine_on_synthetic_samples():
    """Equator, attractor north (0, 0): a sample at (x deg, 0) is exactly x deg away."""
    values = resolve({**EQUATOR, "alpha0_deg": 1.0})
    est = GyrocompassEstimator(values, {"tolerance_deg": 0.05, "hold_revolutions": 2})
    day_ns = 2 * math.pi / W * 1e9
    t = 1

    def feed(x_deg, dt_ns):
        nonlocal t
        t += int(dt_ns)
        est.update(t, (math.radians(x_deg), 0.0))
        return est.verdict()

    assert feed(0.051, 1e9).state == "SETTLING"
    assert est.instantaneous_deg() == pytest.approx(0.051, abs=1e-12)
    assert feed(0.049, 1e9).state == "HOLDING"
    assert feed(0.0, 1.99 * day_ns).state == "HOLDING"
    v = feed(0.01, 0.011 * day_ns)
    assert v.state == "CONVERGED" and v.converged and v.values["held_revolutions"] == pytest.approx(2.001)
    v = feed(0.0501, 1e9)
    assert v.state == "SETTLING" and not v.converged and v.values["held_revolutions"] == 0.0
