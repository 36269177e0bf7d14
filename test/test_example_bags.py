"""The recordings shipped in bags/ (scripts/make_bags.sh): readable by others, and analysable offline."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings

import pytest
from reference import EQUATORIAL_FIG2_4, MOSCOW_STABLE
from support import REPO

BAGS = {
    # bag: (verdict, expected mean, tolerance, source of the number)
    "moscow_stable": ("CONVERGED", MOSCOW_STABLE.mean_rho_deg, 0.05, "reference.MOSCOW_STABLE"),
    "equatorial_fig2_4": ("CONVERGED", EQUATORIAL_FIG2_4.mean_rho_deg, 0.05, "reference.EQUATORIAL_FIG2_4"),
    "gyrocompass_equator_17h": ("CONVERGED", 0.0, 0.05, "distance to the south equilibrium"),
}


@pytest.mark.parametrize("name", sorted(BAGS))
def test_example_bag_opens_with_rosbags_without_warnings(name):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with AnyReader([REPO / "bags" / name], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
            topics = {c.topic: c.msgtype for c in reader.connections}
            n = sum(1 for _ in reader.messages([c for c in reader.connections if c.topic == "/gyro/config"]))
    assert topics["/gyro/gimbal"] == "sensor_msgs/msg/JointState"
    assert topics["/clock"] == "rosgraph_msgs/msg/Clock"
    assert n >= 1


@pytest.mark.parametrize("name", sorted(BAGS))
def test_offline_monitor_on_example_bag(name, ros_env):
    verdict, expected, tol, _source = BAGS[name]
    proc = subprocess.run([sys.executable, "-m", "gyro_sim.app.monitor", "--bag", str(REPO / "bags" / name), "--json"],
                          env=ros_env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result["verdict"] == verdict
    assert abs(result["rho_mean_deg"] - expected) <= tol
    assert result["samples_recorded"] == result["samples_published"]  # the recording lost nothing
