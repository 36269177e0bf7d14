"""Seed 002's gyrocompass model: equations (3), conventions, integration accuracy, stepper.

Reference numbers: the equations themselves (seed 002 eq. 3), the rigid-body
fact that a free gyroscope keeps its axis fixed in inertial space, and
scipy's solve_ivp (DOP853) at rtol 1e-13 as the accuracy reference.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from support import scenario

from gyro_sim.errors import ModelError, ParamsError
from gyro_sim.model.gyrocompass import (
    STEP_FRACTION,
    CompassParams,
    CompassRhs,
    GyrocompassStepper,
    compass_params,
    integrate,
    k_from_period,
    spin_axis_enu,
)
from gyro_sim.model.integrator import STAGES
from gyro_sim.model.stepper import make_stepper, sample_period_s
from gyro_sim.params import resolve
from gyro_sim.theory.compass_equilibria import period_north_s

W = 7.292115e-5
SCENARIOS = ("gyrocompass_equator_17h", "gyrocompass_normal", "gyrocompass_latitude_15")


def compass_values(**over):
    return resolve({"model": "gyrocompass", **over})


@settings(max_examples=200, deadline=None)
@given(
    alpha=st.floats(-2 * math.pi, 2 * math.pi),
    beta=st.floats(-1.5, 1.5),
    lat=st.floats(-90.0, 90.0),
    gamma=st.floats(0.1, 10.0),
    kk=st.floats(0.0, 50.0),
    hh=st.floats(0.0, 5.0),
)
def test_rates_satisfy_equations_3_as_printed(alpha, beta, lat, gamma, kk, hh):
    """The rates put back into seed 002's (3), written exactly as the seed prints them."""
    k, h = kk * gamma * W, hh * gamma * W
    p = CompassParams(gamma, k, h, lat, W)
    da, db = CompassRhs(p).rates(alpha, beta)
    w1, w2 = W * math.cos(math.radians(lat)), W * math.sin(math.radians(lat))
    eq1 = gamma * w2 * math.cos(beta) - gamma * w1 * math.cos(alpha) * math.sin(beta) \
        + gamma * da * math.cos(beta) - k * math.sin(beta)
    eq2 = gamma * w1 * math.sin(alpha) + gamma * db + h * math.sin(beta)
    scale = gamma * W * (1.0 + kk + hh) * (1.0 + abs(math.tan(beta)))
    assert abs(eq1) <= 1e-13 * scale
    assert abs(eq2) <= 1e-13 * scale


def test_spin_axis_convention_enu():
    """alpha = beta = 0 is north and level; positive alpha turns north to west; beta is elevation."""
    assert spin_axis_enu(0.0, 0.0) == pytest.approx((0.0, 1.0, 0.0), abs=1e-15)
    assert spin_axis_enu(math.pi / 2, 0.0) == pytest.approx((-1.0, 0.0, 0.0), abs=1e-15)  # west
    assert spin_axis_enu(math.pi, 0.0) == pytest.approx((0.0, -1.0, 0.0), abs=1e-15)
    assert spin_axis_enu(0.0, math.radians(30.0)) == pytest.approx((0.0, math.sqrt(3) / 2, 0.5), abs=1e-15)
    for a, b in ((0.3, -1.2), (2.5, 0.7), (-3.0, 1.4)):
        assert math.fsum(c * c for c in spin_axis_enu(a, b)) == pytest.approx(1.0, abs=1e-15)


def _rotate(v, axis, angle):
    """Rodrigues: ``v`` turned by ``angle`` about the unit ``axis``."""
    v, axis = np.asarray(v), np.asarray(axis)
    return v * math.cos(angle) + np.cross(axis, v) * math.sin(angle) + axis * axis.dot(v) * (1 - math.cos(angle))


@pytest.mark.parametrize("lat", [-60.0, -20.0, 0.0, 30.0, 55.8, 80.0])
def test_free_gyro_keeps_its_axis_fixed_in_inertial_space(lat):
    """k = h = 0: no torque, so the axis seen from the Earth turns by -w t about Earth's axis.

    This pins down the signs of alpha and beta (and the ENU mapping)
    independently of the seed's figure.  Tolerance 1e-9 on the unit vector.
    """
    values = compass_values(latitude_deg=lat, k=0.0, h=0.0, alpha0_deg=40.0, beta0_deg=10.0,
                            samples_per_revolution=96)
    stepper = GyrocompassStepper(values)
    s0 = np.array(stepper.spin_axis())
    phi = math.radians(lat)
    earth_axis = np.array([0.0, math.cos(phi), math.sin(phi)])  # ENU
    # keep away from the vertical, where (3) is singular
    vertical_gap = abs(math.acos(s0.dot(earth_axis)) - (math.pi / 2 - phi))
    assert vertical_gap > math.radians(5.0)
    dt = sample_period_s(values)
    for n in range(1, 97):
        stepper.advance(dt)
        expected = _rotate(s0, earth_axis, -W * n * dt)
        assert np.max(np.abs(np.array(stepper.spin_axis()) - expected)) < 1e-9


def _reference(rhs, y0, times):
    sol = solve_ivp(lambda t, y: rhs.rates(y[0], y[1]), (0.0, times[-1]), list(y0), method="DOP853",
                    rtol=1e-13, atol=1e-14, t_eval=times)
    assert sol.success
    return sol.y.T


@pytest.mark.parametrize("name", SCENARIOS)
def test_stepper_matches_solve_ivp_on_the_scenarios(name):
    """Fixed-step RK8 on the sample grid vs DOP853 at rtol 1e-13: within 1e-9 rad over the whole run."""
    values = scenario(name)
    stepper = make_stepper(values)
    assert isinstance(stepper, GyrocompassStepper)
    dt = sample_period_s(values)
    n = values["revolutions"] * values["samples_per_revolution"]
    got = []
    for _ in range(n):
        stepper.advance(dt)
        got.append(stepper.positions())
    ref = _reference(stepper.rhs, (math.radians(values["alpha0_deg"]), math.radians(values["beta0_deg"])),
                     dt * np.arange(1, n + 1))
    assert np.max(np.abs(np.array(got) - ref)) < 1e-9


@pytest.mark.parametrize("lat,kk,hh,start_deg", [
    (0.0, 0.5, 1.0, (150.0, 85.0)),     # starts 5 deg from the vertical: fast ring motion
    (45.0, 0.3, 0.05, (100.0, 88.0)),
    (55.8, 514.5, 17.0, (170.0, 80.0)),  # the 84.4 min compass, steep start
])
def test_integration_accurate_near_the_vertical(lat, kk, hh, start_deg):
    """Hard starts near beta = 90 deg, 100 samples a day: still within 1e-9 rad of the reference."""
    p = CompassParams(1.0, kk * W, hh * W, lat, W)
    rhs = CompassRhs(p)
    day = 2 * math.pi / W
    n = 300
    y = tuple(math.radians(a) for a in start_deg)
    got = []
    a, b = y
    for _ in range(n):
        a, b, _ = integrate(rhs, a, b, 3 * day / n)
        got.append((a, b))
    ref = _reference(rhs, y, 3 * day / n * np.arange(1, n + 1))
    assert np.max(np.abs(np.array(got) - ref)) < 1e-9


def test_step_fraction_has_margin():
    """Three times the default step still meets 1e-8 rad on a hard case: the default is not at the edge."""
    p = CompassParams(1.0, 0.5 * W, W, 0.0, W)
    rhs = CompassRhs(p)
    y0 = (math.radians(150.0), math.radians(85.0))
    day = 2 * math.pi / W
    a, b = y0
    for _ in range(96):
        a, b, _ = integrate(rhs, a, b, day / 96, step_fraction=3 * STEP_FRACTION)
    ref = _reference(rhs, y0, np.array([day]))[-1]
    assert max(abs(a - ref[0]), abs(b - ref[1])) < 1e-8


def test_positions_velocities_calls():
    values = compass_values(latitude_deg=10.0, k=0.5 * W, h=W, alpha0_deg=30.0, beta0_deg=-5.0)
    stepper = make_stepper(values)
    assert stepper.joint_names == ("alpha", "beta")
    assert stepper.frame_id == "enu"
    assert stepper.positions() == pytest.approx((math.radians(30.0), math.radians(-5.0)), abs=1e-15)
    assert stepper.calls == 0
    stepper.advance(sample_period_s(values))
    assert stepper.calls > 0 and stepper.calls % STAGES == 0
    assert stepper.velocities() == stepper.rhs.rates(*stepper.positions())
    # velocities really are d/dt of positions (forward difference over 1 s;
    # the motion's time scale is ~1e4 s, so 1e-3 relative is ample)
    a0 = stepper.positions()
    fwd = GyrocompassStepper({**values, "alpha0_deg": math.degrees(a0[0]), "beta0_deg": math.degrees(a0[1])})
    fwd.advance(1.0)
    rate = stepper.velocities()
    assert (fwd.positions()[0] - a0[0]) == pytest.approx(rate[0], rel=1e-3)
    assert (fwd.positions()[1] - a0[1]) == pytest.approx(rate[1], rel=1e-3)


def test_alpha_is_reported_continuous():
    """A free gyro at the equator with its axis off the Earth axis turns the ring right round: alpha unwrapped."""
    values = compass_values(latitude_deg=0.0, k=0.0, h=0.0, alpha0_deg=80.0, beta0_deg=0.0,
                            samples_per_revolution=96)
    stepper = GyrocompassStepper(values)
    dt = sample_period_s(values)
    previous = stepper.positions()[0]
    for _ in range(96):
        stepper.advance(dt)
        a = stepper.positions()[0]
        assert abs(a - previous) < math.pi  # no jumps of 2 pi
        previous = a


def test_k_from_period_round_trip_and_stepper_uses_it():
    for lat in (0.0, 30.0, -55.8):
        for period in (5064.0, 40000.0, 70000.0):
            k = k_from_period(period, 2.0, lat, W)
            assert period_north_s(CompassParams(2.0, k, 0.0, lat, W)) == pytest.approx(period, rel=1e-12)
    stepper = GyrocompassStepper(compass_values(latitude_deg=55.8, period_north_s=5064.0, h=1e-3))
    assert stepper.params.k == pytest.approx(k_from_period(5064.0, 1.0, 55.8, W), rel=1e-15)


@pytest.mark.parametrize("over,match", [
    (dict(latitude_deg=0.0, period_north_s=90000.0), r"period_north_s = 90000.0 exceeds 2 pi / w' = 86164.1 s"),
    (dict(latitude_deg=90.0, period_north_s=5000.0), r"cannot be used at latitude 90.0 deg"),
    (dict(k=1.0, period_north_s=5000.0), r"set either k \(1.0\) or period_north_s \(5000.0\), not both"),
])
def test_bad_period_refused(over, match):
    with pytest.raises(ParamsError, match=match):
        compass_params(compass_values(**over))


@pytest.mark.parametrize("beta0", [90.0, -90.0])
def test_vertical_start_refused(beta0):
    with pytest.raises(ModelError, match=rf"beta0_deg = {beta0} puts the spin axis vertical"):
        GyrocompassStepper(compass_values(beta0_deg=beta0))


def test_reaching_the_vertical_stops_with_model_error():
    """Equator, k < Gamma w, h < sqrt(G^2 w^2 - k^2): the line alpha = arccos(-k/G w) is invariant and
    runs into beta = -90 deg (no saddle on it).  The stepper says so instead of looping or returning NaN."""
    values = compass_values(latitude_deg=0.0, k=0.5 * W, h=0.2 * W, alpha0_deg=120.0, beta0_deg=0.0)
    stepper = GyrocompassStepper(values)
    with pytest.raises(ModelError, match=r"the spin axis reached the vertical \(beta = -89\.99"):
        for _ in range(2000):
            stepper.advance(240.0)


def test_set_values_changes_k_and_h_at_the_next_step():
    values = compass_values(latitude_deg=10.0, period_north_s=30000.0, h=1e-5, alpha0_deg=20.0)
    a = GyrocompassStepper(values)
    a.advance(600.0)
    # the whole set passed back unchanged: nothing changes (k stays the one from the period)
    k_period = a.params.k
    a.set_values(values)
    assert a.params.k == k_period and a.params.h == 1e-5
    a.set_values({"k": 2e-4, "h": 3e-5})
    assert (a.params.k, a.params.h) == (2e-4, 3e-5)
    # a fresh stepper with the new values from the same state follows the same path
    alpha, beta = a.positions()
    b = GyrocompassStepper({**values, "period_north_s": 0.0, "k": 2e-4, "h": 3e-5,
                            "alpha0_deg": math.degrees(alpha), "beta0_deg": math.degrees(beta)})
    a.advance(600.0)
    b.advance(600.0)
    assert a.positions() == pytest.approx(b.positions(), abs=1e-12)


def test_set_values_refuses_bad_values_and_keeps_running_ones():
    a = GyrocompassStepper(compass_values(k=1e-4, h=2e-5))
    for bad in ({"k": -1.0}, {"h": math.nan}, {"h": math.inf}):
        with pytest.raises(ParamsError, match=r"must be a finite number >= 0"):
            a.set_values(bad)
        assert (a.params.k, a.params.h) == (1e-4, 2e-5)
