"""The monitor session (pure): one code path for the live node and ``gyro_monitor --bag``.

Fed as the node feeds it: /gyro/config text, then (stamp, names, positions)
samples.  The gyrocompass cases pin three defects that the node's old
``getattr`` probing hid: runtime option changes had no effect, the
revolution mean came every diagnostics period, and ``reset_jump_samples``
was ignored.
"""

from __future__ import annotations

import math
from typing import List, Tuple

import pytest
import yaml

from gyro_monitor.session import MonitorSession, Outputs
from gyro_sim.errors import GyroSimError
from gyro_sim.model.stepper import make_stepper, sample_period_s
from gyro_sim.params import SIM_NODE, resolve

W = 7.292115e-5
COMPASS = {"model": "gyrocompass", "latitude_deg": 0.0, "k": 0.5 * W, "h": W, "samples_per_revolution": 96,
           "alpha0_deg": 150.0, "beta0_deg": 20.0}


class Collect(Outputs):
    def __init__(self) -> None:
        self.cones: List[float] = []
        self.means: List[Tuple[int, float]] = []
        self.verdicts: List[str] = []
        self.flags: List[bool] = []
        self.processed_ns: List[int] = []
        self.logs: List[Tuple[str, str]] = []

    def cone_angle(self, t_ns: int, rad: float) -> None:
        self.cones.append(rad)

    def revolution_mean(self, t_ns: int, rad: float) -> None:
        self.means.append((t_ns, rad))

    def verdict(self, verdict, estimator, t_ns: int) -> None:
        self.verdicts.append(verdict.state)

    def converged(self, flag: bool, verdict) -> None:
        self.flags.append(flag)

    def processed(self, t_ns: int) -> None:
        self.processed_ns.append(t_ns)

    def log(self, level: str, text: str) -> None:
        self.logs.append((level, text))


def config_text(values) -> str:
    return yaml.safe_dump({SIM_NODE: {"ros__parameters": dict(values)}})


def samples(values, n: int):
    """``n`` samples of the model on the simulator's grid: (stamp, names, positions)."""
    stepper = make_stepper(values)
    dt = sample_period_s(values)
    out = []
    for i in range(1, n + 1):
        stepper.advance(dt)
        out.append((int(round(i * dt * 1e9)), list(stepper.joint_names), list(stepper.positions())))
    return out


@pytest.fixture(scope="module")
def compass():
    values = resolve(COMPASS)
    return values, samples(values, int(3.5 * values["samples_per_revolution"]))


def test_compass_revolution_mean_comes_once_per_revolution(compass):
    values, data = compass
    out = Collect()
    s = MonitorSession({}, outputs=out)
    s.on_config(config_text(values))
    for sample in data:
        s.on_sample(*sample)
    assert s.estimator.revolutions == 3
    assert len(out.means) == 3, out.means
    day_ns = 2 * math.pi / W * 1e9
    # each at the first sample of a new sidereal day after the run's first sample
    for n, (t_ns, rad) in enumerate(out.means, start=1):
        assert data[0][0] + n * day_ns <= t_ns < data[0][0] + n * day_ns + sample_period_s(values) * 1e9 + 1
        assert math.isfinite(rad) and rad >= 0.0
    assert len(out.cones) == len(data) == len(out.processed_ns)


def test_compass_runtime_tolerance_change_takes_effect(compass):
    values, data = compass
    out = Collect()
    s = MonitorSession({"tolerance_deg": 1e-6, "hold_revolutions": 1}, outputs=out)
    s.on_config(config_text(values))
    half = len(data) // 2
    for sample in data[:half]:
        s.on_sample(*sample)
    before = s.estimator.verdict()
    assert before.state == "SETTLING", before.message
    distance = before.values["distance_deg"]
    s.set_options({"tolerance_deg": 2.0 * distance})
    s.on_sample(*data[half])
    after = s.estimator.verdict()
    assert after.values["tolerance_deg"] == 2.0 * distance
    assert after.state == "HOLDING", after.message


def test_compass_honours_reset_jump_samples(compass):
    values, data = compass
    s = MonitorSession({"reset_jump_samples": 10})
    s.on_config(config_text(values))
    for sample in data[:100]:
        s.on_sample(*sample)
    s.on_sample(*data[97])  # 2 sample periods back: out of order, dropped
    v = s.estimator.verdict().values
    assert (v["out_of_order_stamps"], v["resets"], v["samples"]) == (1, 0, 100)
    s.on_sample(*data[50])  # 49 back: a restart
    v = s.estimator.verdict().values
    assert (v["resets"], v["samples"]) == (1, 101)
    s.set_options({"reset_jump_samples": 100})
    for sample in data[51:60]:
        s.on_sample(*sample)
    s.on_sample(*data[10])  # 49 back, now below the threshold
    assert s.estimator.verdict().values["out_of_order_stamps"] == 2


def test_samples_before_the_configuration_are_replayed(compass):
    values, data = compass
    out = Collect()
    s = MonitorSession({}, outputs=out, pending_limit=50)
    for sample in data[:80]:
        s.on_sample(*sample)
    assert s.estimator is None and s.dropped_before_config == 30
    s.on_config(config_text(values))
    assert s.estimator.verdict().values["samples"] == 50  # the newest 50: what a queue of 50 keeps
    assert out.processed_ns == [d[0] for d in data[30:80]]


def test_a_bad_configuration_is_logged_live_and_raised_offline():
    out = Collect()
    live = MonitorSession({}, outputs=out)
    assert not live.on_config("gyro_sim: {ros__parameters: {m21: 7.0}}")
    assert out.logs and out.logs[-1][0] == "error" and "m21" in out.logs[-1][1]
    offline = MonitorSession({}, strict=True)
    with pytest.raises(GyroSimError, match="m21"):
        offline.on_config("gyro_sim: {ros__parameters: {m21: 7.0}}")


def test_own_overrides_win_over_the_configuration():
    s = MonitorSession({}, {"m21": 0.05})
    s.on_config(config_text(resolve({"m21": 0.1, "m22": 0.1})))
    assert s.values["m21"] == 0.05 and s.values["m22"] == 0.1


def test_joint_order_comes_from_the_names():
    s = MonitorSession({})
    s.on_config(config_text(resolve({})))
    s.on_sample(10**9, ["alpha2", "alpha1"], [0.2, 0.1])
    s.on_sample(2 * 10**9, [], [0.1, 0.2])
    assert s.estimator.counters["samples_used"] == 2


def test_a_gap_is_an_error_live_and_keeps_the_verdict_level_offline():
    """Live, nothing may be lost: one sample missing makes /diagnostics ERROR; offline (a salvaged
    bag) the same gap is counted and the verdict keeps the estimator's level."""
    from gyro_monitor.verdict import ERROR
    from gyro_sim.params import load_params_file
    from gyro_sim.resources import scenario_file

    values = resolve(dict(load_params_file(scenario_file("moscow_stable")), samples_per_revolution=40))
    data = samples(values, 30)
    judged = {}
    for live in (True, False):
        s = MonitorSession({}, gaps_are_errors=live)
        s.on_config(config_text(values))
        for i, sample in enumerate(data):
            if i != 9:  # sample 10 lost
                s.on_sample(*sample)
        judged[live] = s.publish_verdict()
        assert judged[live].values["gaps"] == 1 and judged[live].values["missing_samples"] == 1
    assert judged[True].level == ERROR
    assert judged[True].message.startswith("samples lost: 1 missing in 1 gap(s); ")
    assert judged[False].level != ERROR and "samples lost" not in judged[False].message
    assert judged[True].state == judged[False].state  # the state machine is not touched

    whole = MonitorSession({}, gaps_are_errors=True)
    whole.on_config(config_text(values))
    for sample in data:
        whole.on_sample(*sample)
    assert whole.publish_verdict().level != ERROR  # no gap, no error
