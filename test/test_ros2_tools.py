"""The ROS workflow with the real ros2 tools: ros2 run / topic / param / node / launch on a colcon build.

The tools: a ``ros2`` on PATH (a ROS 2 installation), else ros2cli and launch
pip-installed into this venv from a folder of wheels of the Jazzy branches
(``$GYRO_ROS2_TOOLS``, else a ``shared/ros2-tools`` beside the repository, as
on CI), else the tests skip, saying so.  One colcon build serves every test
(the session fixture ``colcon_install``); ``ros2 run`` and ``ros2 launch``
find the package through the ament index (AMENT_PREFIX_PATH from the
install's setup.sh).

Hazards handled: every tool runs in its own session and is stopped by
signalling its process group (``ros2 run`` and ``ros2 launch`` have
children; launch needs SIGINT: on SIGTERM Jazzy's launch leaves its children);
graph queries use ``--no-daemon`` (no daemon outlives the test), and a
query is asked again until it has found what it asks about (:func:`ask`): a
fresh participant's discovery takes 1..3 s here, longer under load, so no
fixed ``--spin-time`` is long enough.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Dict, List, NamedTuple, Optional

import pytest
import yaml
from bag_support import every_sample_missing
from shm_ledger import LEDGER
from support import REPO, wait_until

from gyro_sim import topics
from gyro_sim.model.stepper import sample_period_s
from gyro_sim.params import SIM_NODE, load_params_file, resolve
from gyro_sim.resources import scenario_file

#: every test here drives the real ros2 tools (subprocesses, DDS); the tools' own set-up, a session
#: fixture, runs subprocesses too, before the ros fixtures that would mark a test by themselves
pytestmark = pytest.mark.ros

TOOLS_ENV = "GYRO_ROS2_TOOLS"
#: the per-sample topics of a run with the default (sensor-free) parameters
SAMPLED = tuple(topics.full_name(t) for t in topics.PER_SAMPLE if not topics.BY_NAME[t].optional)
#: how long a tool may take to answer here (2 shared cores; a participant takes 1..3 s to discover)
TOOL_TIMEOUT_S = 90
#: the simulator's line on its first sample (not "still no first sample after 5 s", its wait: under load a
#: test that took that for the first sample Ctrl-C'd a launch that had published nothing, a CI failure)
FIRST_SAMPLE = re.compile(r"\]: first sample after [0-9.]+ s:")


def _tools_folder() -> Optional[Path]:
    given = os.environ.get(TOOLS_ENV)
    folder = Path(given) if given else REPO.parent / "shared" / "ros2-tools"
    return folder if (folder / "install.sh").is_file() else None


def _venv_has_tools() -> bool:
    probe = subprocess.run([sys.executable, "-c", "import ros2cli, ros2launch, launch_ros, composition_interfaces"],
                           capture_output=True)
    return probe.returncode == 0 and (Path(sys.executable).parent / "ros2").is_file()


@pytest.fixture(scope="session")
def ros2_tools() -> Dict[str, str]:
    """Environment additions that put a working ``ros2`` first on PATH (skip if there is none)."""
    on_path = shutil.which("ros2")
    if on_path:
        return {}
    bindir = Path(sys.executable).parent
    # the venv's prefix as the tools install it (composition_interfaces' ament index entry is there)
    prefix = {"PATH": f"{bindir}{os.pathsep}{os.environ.get('PATH', '')}", "AMENT_PREFIX_PATH": sys.prefix}
    if _venv_has_tools():
        return prefix
    folder = _tools_folder()
    if folder is None:
        pytest.skip(f"no ros2 on PATH, none in this venv, and no ros2-tools folder (set {TOOLS_ENV})")
    install = subprocess.run(["bash", str(folder / "install.sh"), sys.prefix], capture_output=True, text=True,
                             timeout=600)
    assert install.returncode == 0, install.stdout[-3000:] + install.stderr[-3000:]
    assert _venv_has_tools(), install.stdout[-3000:]
    return prefix


@pytest.fixture(scope="session")
def ros2_env(ros2_tools, colcon_install) -> Dict[str, str]:
    """This session's ROS environment with the colcon install sourced and the tools first on PATH."""
    install, build = colcon_install
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    base = dict(os.environ, **ros2_tools)
    dump = subprocess.run(["bash", "-c", f". {install}/setup.sh && env -0"], env=base, capture_output=True,
                          timeout=60, check=True).stdout.decode()
    env = dict(line.split("=", 1) for line in dump.split("\0") if "=" in line)
    if ros2_tools.get("AMENT_PREFIX_PATH") and sys.prefix not in env["AMENT_PREFIX_PATH"].split(os.pathsep):
        env["AMENT_PREFIX_PATH"] += os.pathsep + sys.prefix
    assert f"{install}/gyro_sim" in env["AMENT_PREFIX_PATH"].split(os.pathsep), env["AMENT_PREFIX_PATH"]
    yield env
    # a tool that was not told --no-daemon would have left one for this domain
    subprocess.run(["ros2", "daemon", "stop"], env=env, capture_output=True, timeout=60)


class Tools:
    """``ros2`` commands of one test: each in its own session, logged to tmp_path, stopped by group."""

    def __init__(self, env: Dict[str, str], tmp_path: Path):
        self.env, self.tmp_path = env, tmp_path
        self.procs: List[subprocess.Popen] = []

    def start(self, name: str, *args: str) -> subprocess.Popen:
        out = open(self.tmp_path / f"{name}.log", "w")
        proc = subprocess.Popen(["ros2", *args], stdout=out, stderr=subprocess.STDOUT, env=self.env,
                                cwd=self.tmp_path, stdin=subprocess.DEVNULL, start_new_session=True)
        proc.log_name = name  # type: ignore[attr-defined]
        self.procs.append(proc)
        return proc

    def log(self, proc: subprocess.Popen) -> str:
        return (self.tmp_path / f"{proc.log_name}.log").read_text()  # type: ignore[attr-defined]

    def run(self, *args: str, timeout: float = TOOL_TIMEOUT_S) -> str:
        """A command that ends by itself: its output (stdout and stderr)."""
        proc = self.start(f"cmd{len(self.procs)}", *args)
        self.wait(proc, timeout)
        return self.log(proc)

    def wait(self, proc: subprocess.Popen, timeout: float) -> int:
        try:
            return proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"ros2 {' '.join(proc.args[1:])} still running after {timeout} s:\n"
                                 f"{self.log(proc)[-3000:]}") from None

    @staticmethod
    def signal(proc: subprocess.Popen, sig: int) -> None:
        """``sig`` to ``proc``'s process group, its shared-memory files noted first (test/shm_ledger.py)."""
        if proc.poll() is None:
            LEDGER.note(proc.pid)
            os.killpg(proc.pid, sig)

    def interrupt(self, proc: subprocess.Popen, timeout: float = 30) -> int:
        """Ctrl-C: SIGINT to the process group; its exit status."""
        self.signal(proc, signal.SIGINT)
        return self.wait(proc, timeout)

    def stop_all(self) -> None:
        for proc in self.procs:
            self.signal(proc, signal.SIGINT)
        deadline = time.monotonic() + 20
        for proc in self.procs:
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                self.signal(proc, signal.SIGKILL)
                proc.wait(timeout=10)


@pytest.fixture
def tools(ros2_env, tmp_path):
    group = Tools(ros2_env, tmp_path)
    yield group
    group.stop_all()


#: what a ``ros2 param`` command says when its fresh participant has not found the node (or its services) yet
NOT_FOUND = ("Node not found", "Wait for service timed out")


def ask(tools: Tools, *args: str, answered=lambda out: not any(s in out for s in NOT_FOUND)) -> str:
    """``ros2 ARGS`` run again until its output is ``answered`` (within TOOL_TIMEOUT_S): the output."""
    outs: List[str] = []

    def run() -> bool:
        outs.append(tools.run(*args))
        return answered(outs[-1])

    wait_until(None, run, TOOL_TIMEOUT_S, f"ros2 {' '.join(args)} to answer (last: {outs[-1:]})", interval=0)
    return outs[-1]


def param(tools: Tools, verb: str, *args: str) -> str:
    """``ros2 param VERB /gyro_sim ARGS``: each waits up to 10 s for the node on its graph, and is
    asked again if it did not find it (or its services) in time."""
    return ask(tools, "param", verb, "--no-daemon", "--timeout", "10", "/gyro_sim", *args)


def _assert_every_sample(bag: Path, total: int, dt_s: float) -> None:
    missing = every_sample_missing(bag, SAMPLED, total, dt_s)
    assert not missing, "; ".join(missing)


# -- one simulator and monitor, started with ros2 run, seen through the CLI ------------------------

#: samples per second the paced run publishes: a revolution in 7.2 s (moscow_stable's 360 samples)
RATE_HZ = 50.0


class Live(NamedTuple):
    sim: subprocess.Popen
    monitor: subprocess.Popen
    values: dict
    tools: Tools  # the two processes' (their logs)


@pytest.fixture(scope="class")
def live(ros2_env, tmp_path_factory) -> Live:
    """``ros2 run gyro_sim gyro_sim`` with a params file (paced at RATE_HZ, until stopped) and
    ``ros2 run gyro_sim gyro_monitor``, for the tests of one class (:class:`TestOneLiveRun`): a run
    shared by the module would still be on the graph while the launch tests run theirs (two
    /gyro_sim on one domain)."""
    tools = Tools(ros2_env, tmp_path_factory.mktemp("live"))
    values = load_params_file(scenario_file("moscow_stable"))
    dt_s = sample_period_s(resolve(values))
    values.update(real_time_factor=RATE_HZ * dt_s, revolutions=0, m22=0.08)
    params = tools.tmp_path / "paced.yaml"
    params.write_text(yaml.safe_dump({SIM_NODE: {"ros__parameters": values}}))
    sim = tools.start("sim", "run", "gyro_sim", "gyro_sim", "--ros-args", "--params-file", str(params))
    monitor = tools.start("monitor", "run", "gyro_sim", "gyro_monitor")
    try:
        wait_until(None, lambda: FIRST_SAMPLE.search(tools.log(sim)), TOOL_TIMEOUT_S, "the simulator's first sample")
        yield Live(sim, monitor, values, tools)
    finally:
        tools.stop_all()


class TestOneLiveRun:
    """Topics, rate and parameters of one paced run started with ``ros2 run``, seen through the CLI, in
    any order: nothing here changes what another test checks (the parameter test sets m21, which the
    others do not read)."""

    def test_ros2_run_with_a_params_file_and_topic_echo_once_of_every_topic(self, tools, live):
        sim, monitor, values, _ = live
        published = [t for t in topics.TOPICS if not t.optional]
        # With the type given, echo waits for the topic instead of giving up when discovery is slow;
        # it then cannot adapt its QoS to a publisher it has not seen: latched topics need saying so.
        latched = ["--qos-durability", "transient_local", "--qos-reliability", "reliable"]
        echoes = {topics.full_name(t.name): tools.start(f"echo{i}", "topic", "echo", "--once", "--no-daemon",
                                                        "--full-length",
                                      *(latched if t.qos == topics.LATCHED else []), t.name, t.type)
                  for i, t in enumerate(published)}
        for name, proc in echoes.items():
            assert tools.wait(proc, TOOL_TIMEOUT_S) == 0, (name, tools.log(proc)[-2000:])
        out = {name: tools.log(proc) for name, proc in echoes.items()}
        # each printed one message of its type
        assert "position:" in out["/gyro/gimbal"] and "alpha1" in out["/gyro/gimbal"]
        assert "frame_id: earth" in out["/gyro/spin_axis"]
        assert re.search(r"clock:\s+sec: \d+", out["/clock"])
        assert "frame_id: /gyro_monitor" in out["/gyro/ack"]
        assert re.search(r"^data: [-0-9.e]+$", out["/gyro/cone_angle"], re.M)
        assert re.search(r"^data: [-0-9.e]+$", out["/gyro/cone_angle_mean"], re.M)
        assert re.search(r"^data: (true|false)$", out["/gyro/converged"], re.M)
        assert "name: gyro_monitor" in out["/diagnostics"] and "samples_received" in out["/diagnostics"]
        assert "markers:" in out["/gyro/markers"]
        # the latched configuration is the params file's
        config = yaml.safe_load(yaml.safe_load(out["/gyro/config"].split("\n---")[0])["data"])
        running = config[SIM_NODE]["ros__parameters"]
        assert running["real_time_factor"] == values["real_time_factor"] and running["m22"] == 0.08
        assert sim.poll() is None and monitor.poll() is None

    def test_ros2_topic_hz_at_a_real_time_factor(self, tools, live):
        """The simulator paces by wall clock without drift (samples due = elapsed * rtf / dt; after a
        stall it catches up), so a window's rate is off only while a stall of either process sits at
        the window's end, not yet caught up: one report, maybe two (hz reports every second).  The
        median of five reports over 250-message windows (5 s) is within 15 % (seen here: single
        reports at 38.6 after a 1.15 s stall on 2 loaded cores, the others at 50.0 +- 0.1)."""
        hz = tools.start("hz", "topic", "hz", "--window", "250", "--wall-time", "/gyro/gimbal")
        pattern = re.compile(r"average rate: ([0-9.]+)\n\s+min: [0-9.]+s max: [0-9.]+s std dev: [0-9.]+s window: (\d+)")

        def full() -> List[float]:
            return [float(r) for r, w in pattern.findall(tools.log(hz)) if int(w) >= 250]

        wait_until(None, lambda: len(full()) >= 5, TOOL_TIMEOUT_S, "five reports of ros2 topic hz over full windows")
        tools.interrupt(hz)  # (its exit status on Ctrl-C is ros2cli's business: 2 here)
        rates = full()[:5]
        assert abs(statistics.median(rates) - RATE_HZ) <= 0.15 * RATE_HZ, (rates, tools.log(hz)[-1500:])

    def test_ros2_param_set_and_describe_keep_the_declared_types(self, tools, live):
        sim = live.sim
        ok = param(tools, "set", "m21", "0.05")
        assert "Set parameter successful" in ok, ok
        assert "value is: 0.05" in param(tools, "get", "m21")
        for name, value, words in [
            ("m21", "abc", ("m21 must be a number", "'abc'")),
            ("m22", "true", ("m22 must be a number", "True")),
            ("real_time_factor", "-1.0", ("real_time_factor", "-1")),
            ("latitude_deg", "10.0", ("read-only", "latitude_deg")),
        ]:
            out = param(tools, "set", name, value)
            assert "Setting parameter failed" in out and all(w in out for w in words), (name, value, out)
        names = ("m21", "m22", "real_time_factor")
        described = param(tools, "describe", *names)  # one block per name, in order
        blocks = described.split("Parameter name: ")[1:]
        assert [b.split()[0] for b in blocks] == list(names), described
        assert all("Type: double" in b for b in blocks), described
        assert "value is: 0.05" in param(tools, "get", "m21")
        assert "parameters changed at sample" in live.tools.log(sim) and sim.poll() is None


# -- ros2 launch -----------------------------------------------------------------------------------

def _launch(tools: Tools, tmp_path: Path, *args: str) -> subprocess.Popen:
    return tools.start("launch", "launch", "gyro_sim", "gyro_stack.launch.py", f"bag:={tmp_path / 'bag'}", *args)


def test_ros2_launch_runs_to_a_finished_bag_and_exits_0(tools, tmp_path):
    revs = 2
    launch = _launch(tools, tmp_path, f"revolutions:={revs}")
    assert tools.wait(launch, 240) == 0, tools.log(launch)[-4000:]
    log = tools.log(launch)
    values = resolve(load_params_file(scenario_file("moscow_stable")))
    total = revs * values["samples_per_revolution"]
    assert f"done: {total} samples" in log
    for exe in ("gyro_sim", "gyro_monitor", "gyro_record"):
        assert re.search(rf"\[INFO\] \[{exe}-\d+\]: process has finished cleanly", log), (exe, log[-3000:])
    _assert_every_sample(tmp_path / "bag", total, sample_period_s(values))


def test_ros2_node_list_and_ctrl_c_of_ros2_launch(tools, tmp_path):
    """Three nodes on the graph; Ctrl-C mid-run: exit 0 and a finished bag holding every sample published."""
    values = resolve(load_params_file(scenario_file("moscow_stable")))
    dt_s = sample_period_s(values)
    launch = _launch(tools, tmp_path, "revolutions:=0", f"real_time_factor:={RATE_HZ * dt_s}")
    wait_until(None, lambda: FIRST_SAMPLE.search(tools.log(launch)), TOOL_TIMEOUT_S, "the simulator's first sample")
    # `ros2 node list` is a new participant that lists what it discovered within its spin time:
    # under load it missed two nodes once (CI rehearsal under two hogs; the next announcement is
    # DDS's 3 s later), so ask again until the graph it sees holds all three, as a user would
    seen: set = set()

    def all_three(out: str) -> bool:
        seen.update(out.split())
        return {"/gyro_sim", "/gyro_monitor", "/gyro_record"} <= seen

    ask(tools, "node", "list", "--no-daemon", answered=all_three)
    assert tools.interrupt(launch, 60) == 0, tools.log(launch)[-4000:]
    log = tools.log(launch)
    done = re.findall(r"done: (\d+) samples", log)
    assert len(done) == 1 and int(done[0]) > 0, log[-4000:]
    for exe in ("gyro_sim", "gyro_monitor", "gyro_record"):
        assert re.search(rf"\[INFO\] \[{exe}-\d+\]: process has finished cleanly", log), (exe, log[-3000:])
    _assert_every_sample(tmp_path / "bag", int(done[0]), dt_s)

