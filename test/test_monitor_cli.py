"""``gyro_monitor --bag``: the estimator over a recorded bag, offline, as a real subprocess.

Bags are written with the project's BagWriter from the real model's samples
(the simulator's grid and its /gyro/config YAML), so the offline result can
be compared bit for bit with the estimator fed the same numbers in-process.
The CLI runs with ROS_DOMAIN_ID=999, which no DDS participant accepts: a
result proves it never started DDS.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from estimator_support import run_estimator, samples
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from support import scenario

from gyro_sim.params import config_yaml
from gyro_sim.recording.writer import BagWriter
from gyro_sim.stamps import to_time

pytestmark = pytest.mark.ros  # every test runs gyro_monitor --bag as a subprocess

REVS = 30


def write_bag(path, values, data, config_after=0, configs=None):
    """A bag with /gyro/config (after ``config_after`` samples) and /gyro/gimbal."""
    with BagWriter(path) as bag:
        bag.add_topic("/gyro/config", "std_msgs/msg/String")
        bag.add_topic("/gyro/gimbal", "sensor_msgs/msg/JointState")
        cfg = serialize_message(String(data=config_yaml(values)))
        for i, (t_ns, pos) in enumerate(data):
            if i == config_after and configs is None:
                bag.write("/gyro/config", cfg, max(1, t_ns - 1))
            msg = JointState(name=["alpha1", "alpha2"], position=list(pos))
            to_time(t_ns, msg.header.stamp)
            bag.write("/gyro/gimbal", serialize_message(msg), t_ns)
    return path


def gyro_monitor(*args, check=True):
    env = dict(os.environ, ROS_DOMAIN_ID="999")
    proc = subprocess.run([sys.executable, "-m", "gyro_sim.app.monitor", *map(str, args)], capture_output=True,
                          text=True, env=env, timeout=300)
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


@pytest.fixture(scope="module")
def stable_bag(tmp_path_factory):
    values = scenario("moscow_stable")
    data = samples(values, REVS)
    path = write_bag(tmp_path_factory.mktemp("bags") / "stable", values, data, config_after=5)
    return path, values, data


def test_bag_json_equals_the_in_process_estimate(stable_bag):
    path, values, data = stable_bag
    # The fitted cycle off on both sides, as run_estimator has it: the same estimator, like for like,
    # and a third of the CPU (bags/moscow_stable, 24 revolutions: 3.2 s against 11.1 s).  The default
    # analysis, fit included, is test_bag_text_report's; gyro_monitor's JSON of a fit, test_rig_monitor's.
    out = json.loads(gyro_monitor("--bag", path, "--json", "--set", "fit_mode=disabled").stdout)
    ref = run_estimator(values, data)
    for key in ("verdict", "converged", "revolutions", "rho_mean_deg", "predicted", "samples_published",
                "samples_recorded", "bag"):
        assert key in out
    assert out["verdict"] == "CONVERGED" and out["converged"] is True
    assert out["revolutions"] == ref.revolutions
    assert out["rho_mean_deg"] == ref.rho_mean_deg  # bit for bit: same numbers in, same estimator
    assert out["rho_mean_deg"] == pytest.approx(38.347, abs=0.05)
    assert out["samples_recorded"] == out["samples_published"] == REVS * 360
    assert out["bag"] == str(path)
    assert out["predicted"]["exact"]["cycles"][0]["mean_rho_deg"] == pytest.approx(38.347, abs=5e-4)
    assert out["data_only"]["mean_rho_deg"] == ref.data_only.mean_rho_deg
    assert out["identified"]["torques"]["m21"] == ref.identification.values[0]
    assert out["counters"]["samples_used"] == REVS * 360


def test_bag_text_report(stable_bag):
    path, _, _ = stable_bag
    text = gyro_monitor("--bag", path).stdout
    assert "verdict:    CONVERGED (OK)" in text
    assert "converged: mean rho 38.35" in text
    assert f"samples:    {REVS * 360} recorded, {REVS * 360} published" in text
    assert "rho_mean_deg" in text and "first_order_gap_deg" in text


def test_bag_with_lost_samples_and_options(tmp_path):
    values = scenario("moscow_stable")
    data = list(samples(values, 8))
    del data[1000:1010]
    path = write_bag(tmp_path / "lossy", values, data)
    out = json.loads(gyro_monitor("--bag", path, "--json", "--set", "tolerance_deg=0.5").stdout)
    assert out["samples_recorded"] == 8 * 360 - 10 and out["samples_published"] == 8 * 360
    assert out["counters"]["missing_samples"] == 10 and out["counters"]["incomplete_revolutions"] == 1


@pytest.mark.parametrize("args, message", [
    (["--json"], "--json needs --bag"),
    (["--bag", "/nonexistent/bag"], "/nonexistent/bag"),
    (["--bag", "BAG", "--set", "tolerance_deg=-1"], "tolerance_deg must be >= 1e-09, got -1"),
    (["--bag", "BAG", "--set", "nonsense=1"], "unknown parameter 'nonsense'"),
    (["--bag", "BAG", "--set", "tolerance_deg"], "--set expects NAME=VALUE"),
])
def test_bad_input_is_one_line_and_exit_2(stable_bag, args, message):
    path, _, _ = stable_bag
    args = [str(path) if a == "BAG" else a for a in args]
    proc = gyro_monitor(*args, check=False)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gyro_monitor: error:") and message in lines[0]


def test_bag_without_config_is_refused(tmp_path):
    path = tmp_path / "noconfig"
    with BagWriter(path) as bag:
        bag.add_topic("/gyro/gimbal", "sensor_msgs/msg/JointState")
        msg = JointState(name=["alpha1", "alpha2"], position=[0.1, 0.2])
        to_time(1000, msg.header.stamp)
        bag.write("/gyro/gimbal", serialize_message(msg), 1000)
    proc = gyro_monitor("--bag", path, check=False)
    assert proc.returncode == 2
    assert "no /gyro/config in this bag" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_damaged_bag_is_refused(tmp_path, stable_bag):
    src, values, data = stable_bag
    path = write_bag(tmp_path / "cut", values, data[:2000])
    mcap = next(path.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[:-100])  # the summary and footer gone: a killed recorder
    proc = gyro_monitor("--bag", path, check=False)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    # the intact part can still be read on request
    out = json.loads(gyro_monitor("--bag", path, "--json", "--salvage").stdout)
    assert 0 < out["samples_recorded"] <= 2000
