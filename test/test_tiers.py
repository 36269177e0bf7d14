"""The tiers of the suite (test/conftest.py): the quick tier cannot start DDS or a process by mistake."""

from __future__ import annotations

import os
import subprocess

import pytest
from conftest import ROS_FIXTURES, TierError
from test_lint import _ruff


def test_a_subprocess_outside_the_ros_tier_fails_loudly():
    with pytest.raises(TierError, match=r"test_tiers.py::test_a_subprocess.* started a subprocess .*not marked 'ros'"):
        subprocess.run(["true"], check=True)
    with pytest.raises(TierError, match="called os.system"):
        os.system("true")


def test_rclpy_outside_the_ros_tier_fails_loudly():
    import rclpy

    with pytest.raises(TierError, match="initialised an rclpy context"):
        rclpy.init()
    assert not rclpy.ok()


@pytest.mark.lint
def test_the_lint_marker_lets_ruff_through_and_nothing_else():
    assert subprocess.run([_ruff(), "--version"], capture_output=True, timeout=60).returncode == 0
    with pytest.raises(TierError):
        subprocess.run(["true"], check=True)


@pytest.mark.ros
def test_inside_the_ros_tier_processes_start():
    assert subprocess.run(["true"]).returncode == 0


# Marked by conftest's collection hook: were they not, they would run in the quick tier and fail there.
def test_ros_env_marks_its_test(ros_env, request):
    assert request.node.get_closest_marker("ros") is not None


def test_procs_marks_its_test(procs, request):
    assert request.node.get_closest_marker("ros") is not None


def test_rclpy_node_marks_its_test(rclpy_node, request):
    assert request.node.get_closest_marker("ros") is not None
    assert {"ros_env", "procs", "rclpy_node"} == ROS_FIXTURES
