"""The teardown watchdog (gyro_sim.ros.spinning.teardown): a node whose destruction hangs, as Fast DDS's
participant teardown once did in a CI rehearsal, cannot keep the process alive."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros  # every test runs a Python subprocess

REPO = Path(__file__).resolve().parent.parent

HANGING = """
import time
import gyro_sim.ros.spinning as spinning
spinning.TEARDOWN_TIMEOUT_S = 1.0

class HangingNode:  # stands in for a node whose DDS participant never finishes going
    def destroy_node(self):
        time.sleep(60)  # the hang itself (the watchdog must end it), not a synchronisation

spinning.teardown([None, HangingNode()])
"""


def test_a_hanging_teardown_exits_1_and_says_where_it_hung():
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-c", HANGING], cwd=REPO, capture_output=True, text=True, timeout=50)
    took = time.monotonic() - t0
    assert proc.returncode == 1, proc.stderr
    assert took < 30, took  # the watchdog's 1 s, not the node's 60 s
    assert "Timeout (0:00:01)!" in proc.stderr and "destroy_node" in proc.stderr


def test_a_teardown_that_finishes_leaves_no_watchdog_behind():
    code = ("import time, gyro_sim.ros.spinning as s\n"
            "s.TEARDOWN_TIMEOUT_S = 0.5\n"
            "s.teardown([])\n"
            "time.sleep(2)\n"  # outlive the 0.5 s timeout: an absence shows only past its deadline
            "print('still here')\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=50)
    assert proc.returncode == 0 and proc.stdout.strip() == "still here", proc.stderr
