"""Bad data never crashes the estimator and never silently changes an estimate.

Every case feeds moscow_stable (30 revolutions from 60 deg, CONVERGED at the
end) with one defect and compares with the clean run: the defect's counter
is set, the revolution it touches is left out (mean None), and every other
revolution mean, the final verdict, the data-only cycle and the identified
torques are those of the clean run -- bit for bit where the defect cannot
reach them, and stated tolerances where it removes a return from a fit.
"""

from __future__ import annotations

import math

import pytest
from estimator_support import cached_predict, samples
from support import scenario

from gyro_monitor.esg_estimator import EsgEstimator

REVS = 30
SPR = 360


@pytest.fixture(scope="module")
def clean():
    values = scenario("moscow_stable")
    data = list(samples(values, REVS))
    return values, data, feed(values, data)


def feed(values, data, **options):
    """The estimator over ``data``; by default any hole leaves its revolution without a mean
    (``max_hole_samples`` 0), the strictest accounting, and the fitted cycle is off."""
    est = EsgEstimator(values, {"fit_mode": "disabled", "max_hole_samples": 0, **options}, predictor=cached_predict)
    for t_ns, pos in data:
        est.update(t_ns, pos)
    return est


def means(est):
    return {r.index: r.mean_rho_deg for r in est.history}


def assert_final_unchanged(est, ref, exact_fits=True):
    v, w = est.verdict(), ref.verdict()
    assert v.state == w.state == "CONVERGED"
    assert v.values["rho_mean_deg"] == w.values["rho_mean_deg"]
    assert est.revolutions == ref.revolutions
    # the data-only prediction fits every sample: a missing one moves it, by far less than its interval
    d, dref = est.data_only, ref.data_only
    assert d.ok and dref.ok
    assert d.mean_rho_deg == pytest.approx(dref.mean_rho_deg, abs=1e-6)
    assert d.multiplier == pytest.approx(dref.multiplier, abs=1e-5)
    if exact_fits:
        assert est.identification.values == ref.identification.values
    else:
        for a, b in zip(est.identification.values, ref.identification.values):
            assert a == pytest.approx(b, rel=1e-3)


def index_at(data, t_s):
    return min(range(len(data)), key=lambda i: abs(data[i][0] * 1e-9 - t_s))


def mid_index(ref, data, n):
    r = ref.history[n - 1]
    return index_at(data, 0.5 * (r.start_s + r.end_s))


def test_nan_samples(clean):
    values, data, ref = clean
    i = mid_index(ref, data, 10)
    bad = list(data)
    bad[i] = (bad[i][0], (math.nan, bad[i][1][1]))
    bad[i + 5] = (bad[i + 5][0], (bad[i + 5][1][0], math.inf))
    est = feed(values, bad)
    c = est.counters
    assert c["nan_samples"] == 2 and c["gaps"] == 2 and c["missing_samples"] == 2
    assert c["incomplete_revolutions"] == 1
    m, mref = means(est), means(ref)
    assert m[10] is None and mref[10] is not None
    assert {k: v for k, v in m.items() if k != 10} == {k: v for k, v in mref.items() if k != 10}
    assert_final_unchanged(est, ref)
    v = est.verdict()
    assert v.values["nan_samples"] == 2 and "nan_samples 2" in v.message


@pytest.mark.parametrize("hole", [1, 2, 3])
def test_a_short_hole_keeps_its_revolutions_mean(clean, hole):
    """Sensor dropouts: up to max_hole_samples (3) missing samples are interpolated over by the
    cubic stencils on the samples' own times; the revolution keeps its mean, to 1e-6 deg."""
    values, data, ref = clean
    i = mid_index(ref, data, 10)
    est = EsgEstimator(values, {"fit_mode": "disabled"}, predictor=cached_predict)
    for t_ns, pos in data[:i] + data[i + hole:]:
        est.update(t_ns, pos)
    c = est.counters
    assert c["gaps"] == 1 and c["missing_samples"] == hole and c["incomplete_revolutions"] == 0
    m, mref = means(est), means(ref)
    assert m[10] == pytest.approx(mref[10], abs=1e-6)
    assert {k: v for k, v in m.items() if k != 10} == {k: v for k, v in mref.items() if k != 10}
    assert_final_unchanged(est, ref)


def test_a_hole_longer_than_the_limit_is_a_gap(clean):
    values, data, ref = clean
    i = mid_index(ref, data, 10)
    est = EsgEstimator(values, {"fit_mode": "disabled"}, predictor=cached_predict)
    for t_ns, pos in data[:i] + data[i + 4:]:
        est.update(t_ns, pos)
    assert est.counters["incomplete_revolutions"] == 1 and means(est)[10] is None


def test_invalid_samples(clean):
    values, data, ref = clean
    i = mid_index(ref, data, 12)
    bad = list(data)
    # a stamp is integer ns: a fraction of a ns or a bool is as invalid as a missing angle
    bad[i:i] = [(data[i][0], (1.0,)), (data[i][0], None), ("soon", (0.1, 0.2)), (data[i][0], ("a", "b")),
                (data[i][0] - 0.5, data[i][1]), (True, data[i][1])]
    est = feed(values, bad)
    assert est.counters["invalid_samples"] == 6 and "invalid_samples 6" in est.verdict().message
    assert est.counters["incomplete_revolutions"] == 0
    assert means(est) == means(ref)
    assert_final_unchanged(est, ref)


def test_duplicate_stamps(clean):
    values, data, ref = clean
    i = mid_index(ref, data, 10)
    bad = list(data)
    # a repeated stamp, even with different positions, is dropped
    bad.insert(i + 1, (data[i][0], (data[i][1][0] + 0.1, data[i][1][1])))
    bad.insert(i + 1, data[i])
    est = feed(values, bad)
    assert est.counters["duplicate_stamps"] == 2
    assert est.counters["gaps"] == 0 and est.counters["incomplete_revolutions"] == 0
    assert means(est) == means(ref)
    assert_final_unchanged(est, ref)


def test_out_of_order_stamps(clean):
    values, data, ref = clean
    i = mid_index(ref, data, 10)
    bad = list(data)
    bad[i], bad[i + 1] = bad[i + 1], bad[i]
    est = feed(values, bad)
    c = est.counters
    # i+1 arrives with a hole before it, then i arrives late and is dropped
    assert c["out_of_order_stamps"] == 1 and c["gaps"] == 1 and c["missing_samples"] == 1
    assert c["incomplete_revolutions"] == 1 and c["resets"] == 0
    m, mref = means(est), means(ref)
    assert m[10] is None
    assert {k: v for k, v in m.items() if k != 10} == {k: v for k, v in mref.items() if k != 10}
    assert_final_unchanged(est, ref)


def test_gap_inside_a_revolution(clean):
    values, data, ref = clean
    i = mid_index(ref, data, 10)
    est = feed(values, data[:i] + data[i + 10:])
    c = est.counters
    assert c["gaps"] == 1 and c["missing_samples"] == 10 and c["incomplete_revolutions"] == 1
    m, mref = means(est), means(ref)
    assert m[10] is None
    assert {k: v for k, v in m.items() if k != 10} == {k: v for k, v in mref.items() if k != 10}
    # the section values are untouched: the fits are bit for bit the same
    assert_final_unchanged(est, ref)


def test_gap_across_the_section(clean):
    """A hole at a crossing spoils that section value: both revolutions are left out and
    the return chain restarts; the fits lose two returns."""
    values, data, ref = clean
    end = ref.history[9].end_s  # the crossing between revolutions 10 and 11
    i = index_at(data, end)
    est = feed(values, data[:i - 3] + data[i + 3:])
    c = est.counters
    assert c["gaps"] == 1 and c["missing_samples"] == 6 and c["incomplete_revolutions"] == 2
    m, mref = means(est), means(ref)
    assert m[10] is None and m[11] is None
    assert {k: v for k, v in m.items() if k not in (10, 11)} == {k: v for k, v in mref.items() if k not in (10, 11)}
    assert est.identification.returns == ref.identification.returns - 2
    assert_final_unchanged(est, ref, exact_fits=False)


def test_gap_longer_than_a_revolution(clean):
    values, data, ref = clean
    i = mid_index(ref, data, 10)
    n = int(1.5 * SPR)
    est = feed(values, data[:i] + data[i + n:])
    c = est.counters
    assert c["gaps"] == 1 and c["missing_samples"] == n
    # the crossing that ends revolution 10 falls in the hole; after more than 1.5 periods
    # without a return the chain ends and restarts at the first crossing after the hole,
    # so revolutions 10 and 11 never close (none spans the hole)
    assert est.revolutions == ref.revolutions - 2
    assert c["incomplete_revolutions"] == 0
    assert all(r.mean_rho_deg is None or 6.2 < r.duration_tau < 6.4 for r in est.history)
    assert est.verdict().state == "CONVERGED"
    assert est.verdict().values["rho_mean_deg"] == ref.verdict().values["rho_mean_deg"]


def test_time_jumps_back_resets(clean):
    """A restarted simulator (or a replay) starts at t = dt again: reset, say so, and end up
    with exactly the clean run's estimate."""
    values, data, ref = clean
    est = EsgEstimator(values, {"fit_mode": "disabled"}, predictor=cached_predict)
    for t_ns, pos in data[: 10 * SPR]:
        est.update(t_ns, pos)
    assert est.revolutions == 8
    for t_ns, pos in data:
        est.update(t_ns, pos)
    assert est.counters["resets"] == 1
    assert "time jumped back" in est.last_reset
    v = est.verdict()
    assert "reset 1x" in v.message and v.values["resets"] == 1
    assert means(est) == means(ref)
    assert_final_unchanged(est, ref)


def test_small_step_back_is_not_a_reset(clean):
    values, data, ref = clean
    i = mid_index(ref, data, 10)
    bad = list(data)
    bad.insert(i + 1, data[i - 3])  # three samples late: out of order, not a restart
    est = feed(values, bad)
    assert est.counters["resets"] == 0 and est.counters["out_of_order_stamps"] == 1
    assert means(est) == means(ref)
    assert_final_unchanged(est, ref)
