"""Two copies of the test suite on one machine, or two pytest-xdist workers of one, do not see each other's DDS traffic.

Four probes of test/isolation_probe.py run at the same time, each
publishing its own token on the same topic name:

* two with the isolation of test/conftest.py (each claims its own domain;
  localhost discovery), the two pytest-xdist workers of one pytest session,
  as the suite runs (pytest.ini): each must see only its own token and no
  other probe's node on the graph;
* two pytest processes forced into one shared domain (this process's claimed domain, which no
  other suite holds): each must see the other -- the control that proves the
  check above would notice shared traffic.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest
from support import REPO

pytestmark = pytest.mark.ros  # it runs two suites as subprocesses

PROBE = "test/isolation_probe.py"
SECONDS = 2.0


def _start(tmp_path, name: str, peers_dir, peers: int, domain=None, workers: int = 0) -> subprocess.Popen:
    """A pytest session of the probe: in its own process (``workers`` 0), else on that many xdist
    workers, one copy of the probe each."""
    env = {k: v for k, v in os.environ.items() if k != "GYRO_PROBE_DOMAIN"}
    env.update(GYRO_PROBE_DIR=str(peers_dir), GYRO_PROBE_PEERS=str(peers), GYRO_PROBE_SECONDS=str(SECONDS),
               # the control pair publishes once it is matched with its peer; an isolated
               # probe only with itself (it must never match the other)
               GYRO_PROBE_MATCH=str(peers if domain is not None else 1))
    if domain is not None:
        env["GYRO_PROBE_DOMAIN"] = str(domain)
    env["GYRO_PROBE_COPIES"] = str(max(1, workers))
    log = open(tmp_path / f"{name}.log", "w")
    # without hypothesis's plugin, which the probe does not use (it imported hypothesis at each probe
    # session's end: about 1 CPU-s of a process, 5 processes)
    return subprocess.Popen([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                             "-p", "no:hypothesispytest", "-n", str(workers), PROBE],
                            cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)


def _results(directory):
    return [json.loads(p.read_text()) for p in sorted(directory.glob("*.json"))]


def test_two_suites_at_once_see_only_their_own_traffic(tmp_path):
    own_domain = int(os.environ["ROS_DOMAIN_ID"])
    isolated, shared = tmp_path / "isolated", tmp_path / "shared"
    isolated.mkdir()
    shared.mkdir()
    # All four overlap: every probe waits for the others of its experiment,
    # and both experiments start together.
    procs = {"isolated": _start(tmp_path, "isolated", isolated, 2, workers=2)}
    procs.update({f"shared{i}": _start(tmp_path, f"shared{i}", shared, 2, domain=own_domain) for i in range(2)})
    deadline = time.monotonic() + 120
    try:
        for name, proc in procs.items():
            proc.wait(timeout=max(1.0, deadline - time.monotonic()))
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    for name, proc in procs.items():
        assert proc.returncode == 0, f"{name}:\n" + (tmp_path / f"{name}.log").read_text()[-3000:]

    a, b = _results(isolated)
    assert a["domain"] != b["domain"], "two suites claimed the same ROS domain"
    assert own_domain not in (a["domain"], b["domain"])
    for me, other in ((a, b), (b, a)):
        assert me["discovery_range"] == "LOCALHOST"
        assert me["sent"] >= 0.8 * SECONDS * 50
        assert set(me["seen"]) == {me["token"]}, f"probe {me['pid']} saw foreign traffic: {me['seen']}"
        assert f"isolation_probe_{other['pid']}" not in me["nodes"], me["nodes"]

    c, d = _results(shared)
    assert c["domain"] == d["domain"] == own_domain
    for me, other in ((c, d), (d, c)):
        # the control: in one domain the same probes do see each other, messages and nodes
        assert me["seen"].get(other["token"], 0) >= 0.5 * other["sent"], me["seen"]
        assert f"isolation_probe_{other['pid']}" in me["nodes"], me["nodes"]
