"""Two hosts: the simulator in one network namespace, monitor and recorder in another.

The namespaces are joined by a veth pair with addresses from 10.231.<domain>.0/24
assigned inside them only (the third octet is this session's claimed ROS
domain, so two suites never collide); nothing is routed off the machine.
The test creates and removes them (``finally``).  Where network namespaces
cannot be made -- no iproute2, not root, or ``ip netns add`` refused (a
container without CAP_SYS_ADMIN) -- it skips and says which; .ci/run installs
iproute2 and runs as root, so there it runs.

DDS inside the namespaces: discovery range SUBNET with both addresses as
static peers (initial peers: the two nodes in the second namespace find each
other at once, not only at the next multicast announcement), and UDPv4 as the
only transport -- the namespaces share /dev/shm, so Fast DDS' shared-memory
transport would otherwise carry the data past the veth.  The veth's byte
counters prove the traffic crossed.

The same run (moscow_stable, fixed revolutions, deterministic model) on one
host is the reference: same live verdict, same bag counts, and the offline
analyses of the two bags agree exactly.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path
from typing import Dict, List, Optional

import pytest
from support import ProcessGroup

SPR = 90
REVS = 8
SIM_ARGS = ["--scenario", "moscow_stable", "--ros-args", "-p", f"revolutions:={REVS}",
            "-p", f"samples_per_revolution:={SPR}", "-p", "wait_for_ackers:=2", "-p", "rho0_deg:=38.35"]
#: what one sample costs on the wire at least: three messages (/clock 8 bytes, JointState with two
#: names and four doubles, Vector3Stamped) of CDR payload plus RTPS headers; a loose lower bound
MIN_WIRE_BYTES_PER_SAMPLE = 150


def _ip(*args: str) -> str:
    proc = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)
    if proc.returncode != 0:
        raise AssertionError(f"ip {' '.join(args)} failed ({proc.returncode}): {proc.stderr.strip()}")
    return proc.stdout


def _netns_unavailable() -> Optional[str]:
    """Why network namespaces cannot be made here (None: they can; a probe namespace was made and removed)."""
    if shutil.which("ip") is None:
        return "no iproute2 ('ip netns'): apt-get install iproute2, as .ci/run does"
    if os.geteuid() != 0:
        return "not root: 'ip netns add' and veth pairs need root (CI runs as root)"
    probe = f"gyro_probe_{os.getpid() % 100000}"
    made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True, timeout=30)
    if made.returncode != 0:
        return f"'ip netns add' refused ({made.returncode}): {made.stderr.strip()}"
    _ip("netns", "del", probe)
    return None


class TwoHosts:
    """Namespaces ``a`` and ``b`` joined by a veth pair; removed by :meth:`remove`."""

    def __init__(self, domain: int):
        tag = f"{os.getpid() % 100000}"
        self.a, self.b = f"gyro_a_{tag}", f"gyro_b_{tag}"
        self.veth_a, self.veth_b = f"gva{tag}", f"gvb{tag}"  # interface names: 15 characters at most
        self.addr_a, self.addr_b = f"10.231.{domain}.1", f"10.231.{domain}.2"
        self.created: List[str] = []

    def create(self) -> None:
        for ns in (self.a, self.b):
            _ip("netns", "add", ns)
            self.created.append(ns)
        _ip("link", "add", self.veth_a, "type", "veth", "peer", "name", self.veth_b)
        for ns, dev, addr in ((self.a, self.veth_a, self.addr_a), (self.b, self.veth_b, self.addr_b)):
            _ip("link", "set", dev, "netns", ns)
            _ip("-n", ns, "addr", "add", f"{addr}/24", "dev", dev)
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", ns, "link", "set", dev, "up")
            # discovery multicast (239.255.0.1) leaves by the veth: there is no default route
            _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", dev)

    def tx_bytes(self) -> int:
        """Bytes sent by the simulator's end of the veth pair."""
        (info,) = json.loads(_ip("-n", self.a, "-j", "-s", "link", "show", "dev", self.veth_a))
        return int(info["stats64"]["tx"]["bytes"])

    def env(self, base: Dict[str, str]) -> Dict[str, str]:
        return dict(base, ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET", ROS_STATIC_PEERS=f"{self.addr_a};{self.addr_b}",
                    FASTDDS_BUILTIN_TRANSPORTS="UDPv4")

    def remove(self) -> None:
        # deleting a namespace destroys the veth end inside it, and with it the pair
        for ns in reversed(self.created):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=30)
        self.created.clear()


def _run_stack(group: ProcessGroup, bag: Path, env: Dict[str, str], sim_prefix=(), other_prefix=()):
    """Monitor and recorder, then the simulator (it waits for both); the run ends by itself.
    Returns (the monitor's final verdict line, the recorder's count lines, the simulator's log)."""
    py = [sys.executable, "-m"]
    monitor = group.start([*other_prefix, *py, "gyro_sim.app.monitor"], f"monitor_{bag.name}", env=env)
    recorder = group.start([*other_prefix, *py, "gyro_sim.ros.record_node", "-o", str(bag)],
                           f"record_{bag.name}", env=env)
    sim = group.start([*sim_prefix, *py, "gyro_sim.ros.sim_node", *SIM_ARGS], f"sim_{bag.name}", env=env)
    assert group.wait(sim, 120) == 0, group.log(sim)[-3000:]
    for proc in (monitor, recorder):
        proc.send_signal(signal.SIGINT)
    for proc in (monitor, recorder):
        assert group.wait(proc, 30) == 0, group.log(proc)[-3000:]
    verdict = group.log(monitor, "out").strip().splitlines()[-1]
    counts = [line for line in group.log(recorder, "out").splitlines() if line.startswith("  /")]
    return verdict, counts, group.log(sim)


def _offline(bag: Path, env) -> Dict:
    proc = subprocess.run([sys.executable, "-m", "gyro_sim.app.monitor", "--bag", str(bag), "--json"], env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    out.pop("bag")
    return out


def _per_sample(counts: List[str]) -> Dict[str, int]:
    table = dict(line.split() for line in counts)
    return {t: int(table[t]) for t in ("/clock", "/gyro/gimbal", "/gyro/spin_axis")}


def test_simulator_and_monitor_on_two_hosts_give_the_one_host_verdict(tmp_path, ros_env):
    reason = _netns_unavailable()
    if reason:
        pytest.skip(f"two hosts need network namespaces: {reason}")
    domain = int(ros_env["ROS_DOMAIN_ID"])
    total = REVS * SPR
    group = ProcessGroup(tmp_path)
    hosts = TwoHosts(domain)
    try:
        one_verdict, one_counts, _ = _run_stack(group, tmp_path / "one_host", ros_env)

        hosts.create()
        before = hosts.tx_bytes()
        env = hosts.env(ros_env)
        two_verdict, two_counts, sim_log = _run_stack(
            group, tmp_path / "two_hosts", env,
            sim_prefix=("ip", "netns", "exec", hosts.a), other_prefix=("ip", "netns", "exec", hosts.b))
        crossed = hosts.tx_bytes() - before
    finally:
        group.stop_all()
        hosts.remove()
    assert not [ns for ns in (hosts.a, hosts.b) if ns in _ip("netns", "list")], "namespaces left behind"

    assert f"done: {total} samples" in sim_log
    # every sample crossed the veth (UDP only: no shared-memory shortcut between the namespaces)
    assert crossed >= total * MIN_WIRE_BYTES_PER_SAMPLE, f"only {crossed} bytes left the simulator's namespace"
    # nothing lost on either setup, and the same verdict
    assert _per_sample(one_counts) == _per_sample(two_counts) == {t: total for t in _per_sample(one_counts)}
    # started on the cycle (mean rho 38.347 deg, reference.MOSCOW_STABLE): converged within the run
    assert two_verdict == one_verdict and two_verdict.startswith("CONVERGED: "), (one_verdict, two_verdict)
    assert _offline(tmp_path / "two_hosts", ros_env) == _offline(tmp_path / "one_host", ros_env)
