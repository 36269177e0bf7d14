"""Helpers for tests that run real nodes: domains, processes, collecting topics."""

from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence

from shm_ledger import LEDGER

REPO = Path(__file__).resolve().parent.parent
#: gyro_monitor's arguments for a run without its fitted cycle: for the tests that count samples,
#: gaps or topics and never read a verdict, where the fit worker's start and refits (a spawned
#: process, a refit every revolution) would be most of their CPU time
NO_FIT_ARGS = ("--ros-args", "-p", "fit_mode:=disabled")
_LOCK_DIR = Path("/tmp/gyro_sim_test_domains")
_held_locks: list = []

# Domain ids that keep Fast DDS' ports below 65535 and away from 0 (the default).
_DOMAINS = range(1, 101)


def claim_domain() -> int:
    """A ROS_DOMAIN_ID no other process on this machine has claimed (held until exit)."""
    _LOCK_DIR.mkdir(exist_ok=True)
    start = os.getpid() % len(_DOMAINS)
    for i in range(len(_DOMAINS)):
        domain = _DOMAINS[(start + i) % len(_DOMAINS)]
        fh = open(_LOCK_DIR / f"{domain}.lock", "w")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            continue
        _held_locks.append(fh)
        return domain
    raise RuntimeError("no free ROS domain id for the tests")


def ros_env(domain: int) -> Dict[str, str]:
    return {
        "ROS_DOMAIN_ID": str(domain),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
        "PYTHONUNBUFFERED": "1",
        "RCUTILS_COLORIZED_OUTPUT": "0",
    }


class NotedPopen(subprocess.Popen):
    """A Popen that notes its process tree's shared-memory files before each signal (shm_ledger)."""

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            LEDGER.note(self.pid)
        super().send_signal(sig)


class ProcessGroup:
    """Subprocesses of one test, logged to files in the test's tmp_path."""

    def __init__(self, tmp_path: Path):
        self.tmp_path = tmp_path
        self.procs: List[subprocess.Popen] = []

    def start(self, args: Sequence[str], name: str, env: Optional[Dict[str, str]] = None,
              cwd: Optional[Path] = None) -> subprocess.Popen:
        out = open(self.tmp_path / f"{name}.out", "w")
        err = open(self.tmp_path / f"{name}.err", "w")
        proc = NotedPopen(list(args), stdout=out, stderr=err, env=env or dict(os.environ),
                                cwd=str(cwd or REPO), stdin=subprocess.DEVNULL)
        proc.log_name = name  # type: ignore[attr-defined]
        self.procs.append(proc)
        return proc

    def python(self, module: str, *args: str, name: Optional[str] = None, **kw) -> subprocess.Popen:
        return self.start([sys.executable, "-m", module, *args], name or module.rsplit(".", 1)[-1], **kw)

    def log(self, proc: subprocess.Popen, stream: str = "err") -> str:
        return (self.tmp_path / f"{proc.log_name}.{stream}").read_text()  # type: ignore[attr-defined]

    def wait(self, proc: subprocess.Popen, timeout: float) -> int:
        try:
            return proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(
                f"{proc.log_name} still running after {timeout} s; stderr:\n{self.log(proc)[-3000:]}") from None

    def stop_all(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + 10
        for proc in self.procs:
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def keep_all_qos(latched: bool = False):
    """Reliable, keep-all: a probe that must see every message of a stream; ``latched``
    (transient local) for one that must also get every change of a latched topic, not only the last."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    durability = DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE
    return QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE, durability=durability)


class Collector:
    """Subscribes in the test's node and keeps every message (with its arrival order); ``then(msg)``,
    if given, runs after each is kept (one reader of the topic, not a second one beside it)."""

    def __init__(self, node, msg_type, topic: str, qos, then: Optional[Callable[[Any], None]] = None):
        self.messages: list = []
        self._then = then
        self.sub = node.create_subscription(msg_type, topic, self._on, qos)

    def _on(self, msg) -> None:
        self.messages.append(msg)
        if self._then is not None:
            self._then(msg)


def wait_until(nodes, predicate: Callable[[], bool], timeout: float, what: str = "condition",
               interval: float = 0.05) -> None:
    """Wait until ``predicate()`` holds; fail with ``what`` after ``timeout`` s.

    The one polling loop of the suite.  ``nodes``: the rclpy node, or sequence of nodes, to spin
    while waiting (each wait of a spin at most ``interval`` s), or an executor of them (a node of
    another context), or None to sleep ``interval`` s between looks (processes, files, logs).
    """
    from_caller = nodes is not None and hasattr(nodes, "spin_once")
    executor = nodes if from_caller else None
    deadline = time.monotonic() + timeout
    if nodes is not None and not from_caller:
        from rclpy.executors import SingleThreadedExecutor

        executor = SingleThreadedExecutor()
        for node in (nodes if isinstance(nodes, (list, tuple)) else [nodes]):
            executor.add_node(node)
    try:
        while not predicate():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")
            if executor is None:
                time.sleep(interval)
            else:
                executor.spin_once(timeout_sec=interval)
    finally:
        if executor is not None and not from_caller:
            for node in executor.get_nodes():
                executor.remove_node(node)
            executor.shutdown(timeout_sec=0)


#: the environment variable that fixes the seed of the tests' random moments (conftest's ``rng``)
SEED_ENV = "GYRO_TEST_SEED"


def random_seed() -> int:
    """``$GYRO_TEST_SEED`` if set (to replay a failure), else a fresh 32-bit seed."""
    text = os.environ.get(SEED_ENV, "").strip()
    if not text:
        return int.from_bytes(os.urandom(4), "little")
    try:
        return int(text, 0)
    except ValueError:
        raise ValueError(f"{SEED_ENV} must be an integer, got {text!r}") from None


def scenario(name: str, **overrides: Any) -> Dict[str, Any]:
    """The simulator's full parameter set for scenario file ``name`` (and ``overrides``), as the node resolves it."""
    from gyro_sim.params import load_params_file, resolve
    from gyro_sim.resources import scenario_file

    values = dict(load_params_file(scenario_file(name)))
    values.update(overrides)
    return resolve(values)


#: how long a service call waits for its answer before it asks again, s
RESEND_S = 2.0


def service_result(node, send: Callable[[], Any], what: str, timeout: float = 10.0) -> Any:
    """The answer to ``send()`` (a call returning an rclpy Future), asked again every RESEND_S s
    until one of the calls is answered, within ``timeout`` s.

    A service drops an answer that it cannot deliver yet: Fast DDS's server waits only 100 ms for
    the client's reply reader to be discovered before it gives the response up (ros2/rmw_fastrtps
    #390 and #467), and a client that has found the service (``wait_for_services``) may still be
    unknown to it, for seconds under load (a suite run: get_parameters unanswered for 10 s, the
    simulator idle and alive).  Every call sent here may be repeated: it gets, describes, or sets
    the same values again."""
    futures = [send()]
    sent = [time.monotonic()]

    def answered() -> bool:
        if any(f.done() for f in futures):
            return True
        if time.monotonic() - sent[0] >= RESEND_S:
            futures.append(send())
            sent[0] = time.monotonic()
        return False

    try:
        wait_until(node, answered, timeout, what)
    except AssertionError as exc:
        raise AssertionError(f"{exc} ({len(futures)} calls sent)") from None
    return next(f for f in futures if f.done()).result()


def set_parameters(node, client, **params: Any) -> list:
    """``ros2 param set`` through an rclpy AsyncParameterClient: the SetParametersResult of each, in order."""
    from rclpy.parameter import Parameter

    result = service_result(node, lambda: client.set_parameters([Parameter(k, value=v) for k, v in params.items()]),
                            f"set_parameters {params}")
    return list(result.results)


def get_parameters(node, client, *names: str) -> list:
    """``ros2 param get`` through an rclpy AsyncParameterClient: the Python values, in order."""
    from rclpy.parameter import parameter_value_to_python

    result = service_result(node, lambda: client.get_parameters(list(names)), f"get_parameters {names}")
    return [parameter_value_to_python(v) for v in result.values]


def write_unsettled_params(path: Path, spr: int) -> Path:
    """moscow_stable at ``spr`` samples per revolution in a params file whose monitor never
    calls the run settled (benchmarks run a fixed number of revolutions)."""
    import yaml

    from gyro_sim.params import load_params_file
    from gyro_sim.resources import scenario_file

    values = load_params_file(scenario_file("moscow_stable"))
    values["samples_per_revolution"] = spr
    path.write_text(yaml.safe_dump({"gyro_sim": {"ros__parameters": values},
                                    "gyro_monitor": {"ros__parameters": {"hold_revolutions": 1_000_000}}}))
    return path


def tracked_files() -> List[str]:
    """The repository's files as git knows them (what a fresh clone would build)."""
    out = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, capture_output=True, check=True).stdout
    return [p for p in out.decode().split("\0") if p]


def colcon_build(root: Path):
    """``colcon build`` of the tracked files in a workspace under ``root``: (install dir, CompletedProcess)."""
    import shutil

    src = root / "ws" / "src" / "gyro_sim"
    for rel in tracked_files():
        if not (REPO / rel).is_file():
            continue  # deleted in the work tree but not yet committed
        dest = src / rel
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / rel, dest)
    colcon = Path(sys.executable).parent / "colcon"
    build = subprocess.run([str(colcon), "build", "--event-handlers", "console_direct-"], cwd=root / "ws",
                           env=dict(os.environ), capture_output=True, text=True, timeout=300)
    return root / "ws" / "install", build


def refusal_in_one_line(main: Callable[[Sequence[str]], Any], args: Sequence[str], capsys) -> str:
    """Run a CLI's ``main(args)``: it must exit 2 with one line on stderr, which is returned."""
    import pytest

    with pytest.raises(SystemExit) as exit_:
        main(args)
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    return err
