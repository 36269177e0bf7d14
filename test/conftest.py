"""Test isolation for everything that talks DDS.

Each pytest process claims a ROS domain of its own (an flock on a file per
domain id, so two copies of the suite on one machine never share one),
discovers on localhost only, and at the end removes the Fast DDS
shared-memory files that it created and that no live process holds.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import support  # noqa: E402

DOMAIN = support.claim_domain()
os.environ.update(support.ros_env(DOMAIN))
_SHM_BEFORE = support.shm_files()


def pytest_report_header(config):
    return f"ROS_DOMAIN_ID={DOMAIN} (claimed), discovery LOCALHOST, rmw {os.environ['RMW_IMPLEMENTATION']}"


def pytest_sessionfinish(session, exitstatus):
    support.remove_stale_shm(created_after=_SHM_BEFORE)


@pytest.fixture
def ros_env():
    """Environment for subprocesses: this session's domain, localhost discovery."""
    return dict(os.environ)


@pytest.fixture
def procs(tmp_path):
    """Start processes that are stopped (SIGINT, then SIGKILL) when the test ends."""
    group = support.ProcessGroup(tmp_path)
    yield group
    group.stop_all()


@pytest.fixture
def rclpy_node():
    """An rclpy context and node in the test process, torn down afterwards."""
    import rclpy

    rclpy.init()
    node = rclpy.create_node(f"test_probe_{os.getpid()}")
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


@pytest.fixture(scope="session")
def colcon_install(tmp_path_factory):
    """One ``colcon build`` of the tracked files per session: ``(install dir, build result)``.

    Shared by test_colcon.py and test_ros2_tools.py (a build takes 10..30 s here)."""
    return support.colcon_build(tmp_path_factory.mktemp("colcon"))
