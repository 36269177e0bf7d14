"""Bad input against the whole stack: the live parameter service, params files, damaged bags.

* Parameters (hypothesis): random names, values and types sent to the running
  simulator's parameter service.  The oracle is the parameter table
  (gyro_sim/params.py: :meth:`ParamSpec.check`, ``read_only``) plus the
  model's own consistency check (:func:`gyro_sim.model.stepper.make_stepper`):
  every refused value comes back with a reason and leaves the parameter and
  the published /gyro/config as they were; every accepted one is applied
  (read back, and announced on /gyro/config); the node publishes throughout.
* Params files: every executable, every kind of malformed file -> exit 2,
  one line on stderr naming the file and the problem, no traceback.
* Bags: every bag-reading executable on truncated, bit-flipped, metadata-less
  or empty input -> exit 2 with one line naming the file, within
  TIME_BOUND_S of CPU time (process start included), no traceback.
"""

from __future__ import annotations

import json
import math
import random
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from support import REPO, Collector, ProcessGroup, get_parameters, keep_all_qos, scenario, set_parameters, wait_until

from gyro_sim.errors import GyroSimError
from gyro_sim.model.stepper import EsgStepper, make_stepper, sample_period_s, sample_stamp_ns
from gyro_sim.params import RUNTIME_PARAMS, SIM_NODE, SIM_PARAMS
from gyro_sim.recording import BagReader, BagWriter

SPECS = {s.name: s for s in SIM_PARAMS}
#: CPU seconds for a process start (~1 s here) plus reading a small bag: only catches runaway work.  CPU time,
#: not wall time: under load (load average 16 on these 2 cores) a process start alone took more than 15 s
TIME_BOUND_S = 15.0
#: wall seconds after which a process that should have ended on its bad input is taken to hang
HANG_S = 120.0


def _one_line_exit_2(proc: subprocess.CompletedProcess, prog: str, *words: str) -> None:
    err = proc.stderr
    assert proc.returncode == 2, f"{prog}: exit {proc.returncode}, stderr:\n{err[-3000:]}"
    assert "Traceback" not in err, err[-3000:]
    lines = err.strip().splitlines()
    assert len(lines) == 1, f"{prog}: expected one line on stderr, got {len(lines)}:\n{err[-3000:]}"
    assert lines[0].startswith(f"{prog}: error:"), lines[0]
    for word in words:
        assert word in lines[0], f"{word!r} not in {lines[0]!r}"


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _run(args: Sequence[str], env, cwd: Path = REPO, timeout: float = HANG_S) -> subprocess.CompletedProcess:
    """``python ARGS`` to its end; ``cpu_s``: the CPU time it took (this test starts no other child meanwhile)."""
    t0 = _children_cpu_s()
    try:
        proc = subprocess.run([sys.executable, *args], env=env, cwd=str(cwd), capture_output=True, text=True,
                              timeout=timeout, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired as exc:
        raise AssertionError(f"{' '.join(args)} still running after {timeout} s (a bad input must end it); "
                             f"stderr: {(exc.stderr or b'')[-2000:]!r}") from None
    proc.cpu_s = _children_cpu_s() - t0  # type: ignore[attr-defined]
    return proc


# -- the live parameter service (hypothesis) ------------------------------------------------------

#: ~200 samples per wall second: visible progress, little load
RTF = 200.0 * 86164.0905 / 360.0
RUNTIME = tuple(sorted(RUNTIME_PARAMS))


class Live:
    def __init__(self, node, sim, client, gimbal, configs):
        self.node, self.sim, self.client, self.gimbal, self.configs = node, sim, client, gimbal, configs


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    import rclpy
    from rclpy.parameter_client import AsyncParameterClient
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from gyro_sim.ros.qos import DATA_QOS

    rclpy.init()
    node = rclpy.create_node("bad_input_probe")
    group = ProcessGroup(tmp_path_factory.mktemp("live_sim"))
    try:
        sim = group.python("gyro_sim.ros.sim_node", "--scenario", "moscow_stable", "--ros-args",
                           "-p", f"real_time_factor:={RTF}", name="sim")
        client = AsyncParameterClient(node, SIM_NODE)
        assert client.wait_for_services(30.0), group.log(sim)
        gimbal = Collector(node, JointState, "/gyro/gimbal", DATA_QOS)
        configs = Collector(node, String, "/gyro/config", keep_all_qos(latched=True))
        wait_until(node, lambda: configs.messages and len(gimbal.messages) > 5, 30, "the simulator's first samples")
        yield Live(node, sim, client, gimbal, configs)
        assert sim.poll() is None, "the simulator died:\n" + group.log(sim)[-3000:]
        assert "Traceback" not in group.log(sim)
    finally:
        group.stop_all()
        node.destroy_node()
        rclpy.try_shutdown()


def _get(live: Live, name: str) -> Any:
    (value,) = get_parameters(live.node, live.client, name)
    return value


def _set(live: Live, name: str, value: Any):
    (result,) = set_parameters(live.node, live.client, **{name: value})
    return result


def _config(live: Live) -> Dict[str, Any]:
    import yaml

    return yaml.safe_load(live.configs.messages[-1].data)[SIM_NODE]["ros__parameters"]


def expected_refusal(state: Dict[str, Any], name: str, value: Any) -> Optional[str]:
    """Why the node must refuse ``name := value`` in ``state`` (None: it must accept)."""
    spec = SPECS.get(name)
    if spec is None:
        return "not declared"
    if spec.read_only:
        return "read-only"
    reason = spec.check(value)
    if reason:
        return reason
    trial = dict(state, **{name: spec.coerce(value)})
    try:
        make_stepper(trial)
    except (ValueError, GyroSimError) as exc:
        return str(exc)
    return None


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b and type(a) is type(b) or (isinstance(a, (int, float)) and isinstance(b, (int, float))
                                              and not isinstance(a, bool) and not isinstance(b, bool) and a == b)


_finite = st.floats(allow_nan=False, allow_infinity=False)
SCALARS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-1.2e3, max_value=1.2e3),  # around the torque range's edges
    st.integers(min_value=-(2 ** 63), max_value=2 ** 63 - 1),
    st.integers(min_value=-5, max_value=1100),
    st.booleans(),
    st.text(max_size=12),
    st.sampled_from(["polar", "equatorial", "custom", "esg", "gyrocompass", "0.1", "nan", ""]),
)
VALUES = st.one_of(
    SCALARS,
    st.lists(_finite, min_size=1, max_size=4),
    st.lists(st.integers(min_value=-400, max_value=400), min_size=1, max_size=4),
    st.lists(st.booleans(), min_size=1, max_size=3),
    st.lists(st.text(max_size=5), min_size=1, max_size=3),
)
NAMES = st.one_of(st.sampled_from(sorted(SPECS)), st.sampled_from(RUNTIME),
                  st.sampled_from(["m99", "latitude", "M21", "gyro_sim.m21"]))


@pytest.mark.ros
@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(changes=st.lists(st.tuples(NAMES, VALUES), min_size=1, max_size=3))
def test_random_parameters_through_the_live_parameter_service(live, changes):
    state = scenario("moscow_stable")
    state["real_time_factor"] = RTF
    current = {name: _get(live, name) for name in {n for n, _ in changes if n in SPECS}}
    touched = []
    for name, value in changes:
        want = expected_refusal(state, name, value)
        result = _set(live, name, value)
        event("accepted" if want is None else "refused")
        if want is None:
            assert result.successful, f"{name} := {value!r} is valid but was refused: {result.reason}"
            state[name] = SPECS[name].coerce(value)
            current[name] = value
            touched.append(name)
        else:
            assert not result.successful, f"{name} := {value!r} must be refused ({want})"
            assert result.reason.strip(), f"{name} := {value!r} refused without a reason"
        if name in SPECS:
            assert _same(_get(live, name), current[name]), (name, value, current[name])
    if touched:
        # applied, not only stored: the node announces its running values on /gyro/config
        wait_until(live.node, lambda: all(_same(_config(live)[n], state[n]) for n in touched), 10,
                   f"/gyro/config with {touched}")
    # back to the scenario's runtime values, so that every example starts alike
    for name in set(touched):
        base = scenario("moscow_stable")[name] if name != "real_time_factor" else RTF
        assert _set(live, name, base).successful
    assert live.sim.poll() is None
    seen = len(live.gimbal.messages)
    wait_until(live.node, lambda: len(live.gimbal.messages) > seen, 10, "samples after the changes")


@pytest.mark.ros
def test_refusal_reasons_name_the_parameter(live):
    """The refusal reasons people read (examples; the property above covers the rest)."""
    for name, value, words in [
        ("m21", float("nan"), ("m21", "nan")),
        ("m22", "strong", ("m22", "strong")),
        ("mc1", 1e4, ("mc1",)),
        ("real_time_factor", [1.0, 2.0], ("real_time_factor",)),
        ("base", "equatorial", ("base", "read-only")),
        # (an undeclared name is refused by rclpy before the node sees it, with rclpy's own
        # reason "Invalid access to undeclared parameter(s): []": not ours to word)
    ]:
        result = _set(live, name, value)
        assert not result.successful
        assert all(w in result.reason for w in words), (name, value, result.reason)


# -- malformed params files -----------------------------------------------------------------------

BAD_FILES = {
    # kind: (text for node NODE, words the message must contain)
    "bad_yaml": ("NODE:\n  ros__parameters:\n    KEY: [oops\n", ("not valid YAML",)),
    "tab_indent": ("NODE:\n\tros__parameters: {}\n", ("not valid YAML",)),
    "unknown_key": ("NODE:\n  ros__parameters:\n    frobnicate: 1\n", ("frobnicate",)),
    "wrong_type": ("NODE:\n  ros__parameters:\n    KEY: TYPO\n", ("KEY",)),
    "missing_value": ("NODE:\n  ros__parameters:\n    KEY:\n", ("KEY", "no value")),
    "not_a_mapping": ("- just\n- a list\n", ()),
    "no_such_file": (None, ("no such",)),
}


@pytest.fixture(scope="module")
def small_bag(tmp_path_factory) -> Path:
    """A real, valid recording: the simulator's model and message types, written by BagWriter."""
    return _write_real_bag(tmp_path_factory.mktemp("bags") / "small", revolutions=2, spr=90)


def _executables(bag: Path, out: Path):
    """Each executable: (prog, node whose section it reads, a typed key and a wrong value for it, argv(file))."""
    return [
        ("gyro_sim", "gyro_sim", "m21", "fast",
         lambda f: ["-m", "gyro_sim.ros.sim_node", "--ros-args", "--params-file", f]),
        ("gyro_monitor", "gyro_monitor", "tolerance_deg", "wide",
         lambda f: ["-m", "gyro_sim.app.monitor", "--ros-args", "--params-file", f]),
        ("gyro_record", "gyro_record", "use_sim_time", "maybe",
         lambda f: ["-m", "gyro_sim.ros.record_node", "-o", str(out / "rec"), "--ros-args", "--params-file", f]),
        ("gyro_replay", "gyro_replay", "use_sim_time", "maybe",
         lambda f: ["-m", "gyro_sim.ros.replay_node", str(bag), "--rate", "0", "--delay", "0",
                    "--ros-args", "--params-file", f]),
        ("gyro_stack", "gyro_sim", "m21", "fast",
         lambda f: ["-m", "gyro_sim.app.stack", "--no-bag", "--quiet", "--revolutions", "1", "--params", f]),
        ("gyro_predict", "gyro_sim", "m21", "fast", lambda f: ["-m", "gyro_sim.app.predict", "--params", f]),
        ("gyro_plot", "gyro_sim", "m21", "fast",
         lambda f: ["-m", "gyro_sim.app.plot", "fmu", "--params", f, "-o", str(out / "f.png")]),
    ]


PROGS = ["gyro_sim", "gyro_monitor", "gyro_record", "gyro_replay", "gyro_stack", "gyro_predict", "gyro_plot"]


@pytest.mark.parametrize("kind", list(BAD_FILES))
@pytest.mark.parametrize("prog", PROGS)
def test_malformed_params_file_is_one_line_and_exit_2(ros_env, tmp_path, small_bag, prog, kind):
    ((_, node, key, wrong, argv),) = [e for e in _executables(small_bag, tmp_path) if e[0] == prog]
    template, words = BAD_FILES[kind]
    path = tmp_path / f"{kind}.yaml"
    if template is not None:
        path.write_text(template.replace("NODE", node).replace("KEY", key).replace("TYPO", wrong))
    words = tuple(w.replace("KEY", key) for w in words)
    proc = _run(argv(str(path)), ros_env)
    _one_line_exit_2(proc, prog, str(path), *words)
    assert not (tmp_path / "rec").exists(), "a refused start left a bag directory behind"


def test_a_missing_value_in_another_nodes_section_is_refused_too(ros_env, tmp_path):
    """rcl parses the whole file for every node: a null anywhere makes it unusable."""
    path = tmp_path / "other.yaml"
    path.write_text("gyro_sim:\n  ros__parameters:\n    m21:\n")
    proc = _run(["-m", "gyro_sim.app.monitor", "--ros-args", "--params-file", str(path)], ros_env)
    _one_line_exit_2(proc, "gyro_monitor", str(path), "m21")


# -- damaged bags ---------------------------------------------------------------------------------

def _write_real_bag(path: Path, revolutions: int, spr: int, chunk_bytes: int = 4096) -> Path:
    """The stack's per-sample topics and /gyro/config from the real model, CDR by rclpy."""
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from gyro_sim.params import config_yaml
    from gyro_sim.stamps import to_time

    values = scenario("moscow_stable", samples_per_revolution=spr)
    stepper = EsgStepper(values)
    dt = sample_period_s(values)
    t_wall = 1_700_000_000_000_000_000
    with BagWriter(path, chunk_bytes=chunk_bytes) as w:
        for topic, type_name in (("/gyro/config", "std_msgs/msg/String"), ("/clock", "rosgraph_msgs/msg/Clock"),
                                 ("/gyro/gimbal", "sensor_msgs/msg/JointState"),
                                 ("/gyro/spin_axis", "geometry_msgs/msg/Vector3Stamped")):
            w.add_topic(topic, type_name)
        w.write("/gyro/config", serialize_message(String(data=config_yaml(values))), t_wall, t_wall)
        for i in range(1, revolutions * spr + 1):
            stepper.advance(dt)
            t = sample_stamp_ns(i, dt)
            log = t_wall + i * 1_000_000
            clock, gimbal, axis = Clock(), JointState(name=["alpha1", "alpha2"]), Vector3Stamped()
            to_time(t, clock.clock)
            to_time(t, gimbal.header.stamp)
            to_time(t, axis.header.stamp)
            gimbal.position = list(stepper.positions())
            gimbal.velocity = list(stepper.velocities())
            axis.vector.x, axis.vector.y, axis.vector.z = stepper.spin_axis()
            for topic, msg in (("/clock", clock), ("/gyro/gimbal", gimbal), ("/gyro/spin_axis", axis)):
                w.write(topic, serialize_message(msg), log, t)
    return path


def _readers(out: Path):
    """Every executable that reads a bag: (prog, argv(bag dir))."""
    return {
        "gyro_monitor": lambda b: ["-m", "gyro_sim.app.monitor", "--bag", str(b), "--json"],
        "gyro_replay": lambda b: ["-m", "gyro_sim.ros.replay_node", str(b), "--rate", "0", "--delay", "0"],
        "gyro_plot": lambda b: ["-m", "gyro_sim.app.plot", "bag", str(b), "-o", str(out / "rho.png")],
    }


READERS = ["gyro_monitor", "gyro_replay", "gyro_plot"]
#: readers whose main() runs without DDS: the long sweeps call it in this process (milliseconds
#: instead of a process start each); every kind of damage also goes through the real processes
IN_PROCESS = ["gyro_monitor", "gyro_plot"]


class Outcome:
    def __init__(self, returncode: int, stderr: str, cpu_s: float):
        self.returncode, self.stderr, self.cpu_s = returncode, stderr, cpu_s


def _in_process(prog: str, argv: Sequence[str]) -> Outcome:
    """``main(argv)`` of a reader here; any exception but SystemExit is a traceback the user would see."""
    import contextlib
    import importlib
    import io

    module = importlib.import_module(argv[1])
    err, out = io.StringIO(), io.StringIO()
    t0 = time.process_time()
    code = 0
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            module.main(list(argv[2:]))
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
    return Outcome(code, err.getvalue(), time.process_time() - t0)


def _damaged_copy(src: Path, dst: Path, data: Optional[bytes] = None) -> Path:
    shutil.copytree(src, dst)
    if data is not None:
        (dst / f"{src.name}_0.mcap").write_bytes(data)
    return dst


def _check_refused(proc, prog: str, bag: Path) -> None:
    _one_line_exit_2(proc, prog, str(bag))
    assert proc.cpu_s < TIME_BOUND_S, f"{prog} took {proc.cpu_s:.1f} s of CPU"


def _read_all(bag: Path):
    with BagReader(bag) as r:
        return [(m.topic, m.data, m.log_time_ns, m.publish_time_ns) for m in r.messages()]


def test_the_intact_bag_reads(small_bag, ros_env, tmp_path):
    """The control: what the damaged copies are compared against reads fine with every reader."""
    for prog, argv in _readers(tmp_path).items():
        proc = _run(argv(small_bag), ros_env)
        assert proc.returncode == 0, f"{prog}: {proc.stderr[-3000:]}"
        if prog == "gyro_monitor":
            summary = json.loads(proc.stdout)
            assert summary["samples_recorded"] == summary["samples_published"] == 180
    for prog in IN_PROCESS:
        assert _in_process(prog, _readers(tmp_path)[prog](small_bag)).returncode == 0


def _cuts(data: bytes, k: int, seed: int) -> List[int]:
    header_end = 8 + 9 + int.from_bytes(data[9:17], "little")
    size = len(data)
    rng = random.Random(seed)
    fixed = {0, 1, 7, 8, header_end - 1, header_end + 1, size // 2, size - 1, size - 9}
    return sorted(fixed | set(rng.sample(range(header_end + 2, size - 10), k)))


def _flips(data: bytes, k: int, seed: int) -> List[bytes]:
    rng = random.Random(seed)
    out = []
    for _ in range(k):
        damaged = bytearray(data)
        damaged[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
        out.append(bytes(damaged))
    return out


@pytest.mark.parametrize("prog", IN_PROCESS)
def test_truncations_at_many_offsets_are_refused(small_bag, tmp_path, prog):
    data = (small_bag / "small_0.mcap").read_bytes()
    argv = _readers(tmp_path)[prog]
    cuts = _cuts(data, 60, seed=11)
    for cut in cuts:
        bag = _damaged_copy(small_bag, tmp_path / f"cut{cut}" / "small", data[:cut])
        _check_refused(_in_process(prog, argv(bag)), prog, bag)


@pytest.mark.parametrize("prog", IN_PROCESS)
def test_bit_flips_are_refused_or_read_unchanged(small_bag, tmp_path, prog):
    """CRCs cover chunks, data section and summary: a flip is refused, or (if it hit bytes no
    reader uses) the bag still reads strictly to the very same messages."""
    data = (small_bag / "small_0.mcap").read_bytes()
    intact = _read_all(small_bag)
    argv = _readers(tmp_path)[prog]
    flips = _flips(data, 60, seed=5)
    refused = 0
    for k, damaged in enumerate(flips):
        bag = _damaged_copy(small_bag, tmp_path / f"flip{k}" / "small", damaged)
        outcome = _in_process(prog, argv(bag))
        if outcome.returncode == 2:
            _check_refused(outcome, prog, bag)
            refused += 1
            continue
        assert outcome.returncode == 0, outcome.stderr[-3000:]
        assert _read_all(bag) == intact, f"flip {k} read without error but changed the messages"
    assert refused >= len(flips) - 3, f"{prog}: only {refused} of {len(flips)} flips refused"


METADATA_CASES = {
    "missing": None,
    "empty": "",
    "bad_yaml": "rosbag2_bagfile_information: [1\n",
    "wrong_version": "rosbag2_bagfile_information:\n  version: 10\n",
    "truncated": "CUT",
    "wrong_count": "COUNT",
}
STORAGE_CASES = ["empty_dir", "no_storage_file", "empty_storage_file", "not_mcap"]


def _metadata_damaged(small_bag: Path, dst: Path, case: str) -> Path:
    bag = _damaged_copy(small_bag, dst)
    meta = bag / "metadata.yaml"
    text = METADATA_CASES[case]
    if text is None:
        meta.unlink()
    elif text == "CUT":
        meta.write_text(meta.read_text()[: len(meta.read_text()) // 2])
    elif text == "COUNT":
        meta.write_text(meta.read_text().replace("message_count: 180\n", "message_count: 181\n", 1))
        assert "message_count: 181" in meta.read_text()
    else:
        meta.write_text(text)
    return bag


def _storage_damaged(small_bag: Path, bag: Path, case: str) -> Path:
    if case == "empty_dir":
        bag.mkdir(parents=True)
        return bag
    _damaged_copy(small_bag, bag)
    mcap = bag / "small_0.mcap"
    if case == "no_storage_file":
        mcap.unlink()
    elif case == "empty_storage_file":
        mcap.write_bytes(b"")
    else:
        mcap.write_bytes(b"this is not an mcap file at all\n" * 10)
    return bag


@pytest.mark.parametrize("prog", IN_PROCESS)
def test_missing_corrupt_metadata_and_empty_storage_are_refused(small_bag, tmp_path, prog):
    argv = _readers(tmp_path)[prog]
    for case in METADATA_CASES:
        bag = _metadata_damaged(small_bag, tmp_path / f"meta_{case}" / "small", case)
        _check_refused(_in_process(prog, argv(bag)), prog, bag)
    for case in STORAGE_CASES:
        bag = _storage_damaged(small_bag, tmp_path / f"storage_{case}" / "small", case)
        _check_refused(_in_process(prog, argv(bag)), prog, bag)


def _every_kind_of_damage(small_bag: Path, root: Path) -> List[Path]:
    """One of each: truncated header, cut mid-chunk, cut summary, a flip, each metadata and storage case."""
    data = (small_bag / "small_0.mcap").read_bytes()
    bags = []
    for name, damaged in (("cut_header", data[:12]), ("cut_middle", data[: len(data) // 2]),
                          ("cut_summary", data[:-9]), ("flip", _flips(data, 1, seed=3)[0])):
        bags.append(_damaged_copy(small_bag, root / name / "small", damaged))
    for case in ("missing", "bad_yaml", "wrong_count"):
        bags.append(_metadata_damaged(small_bag, root / f"meta_{case}" / "small", case))
    for case in ("empty_dir", "no_storage_file"):
        bags.append(_storage_damaged(small_bag, root / f"storage_{case}" / "small", case))
    return bags


@pytest.mark.parametrize("prog", READERS)
def test_every_kind_of_damage_through_the_real_executable(small_bag, ros_env, tmp_path, prog):
    """The processes themselves: exit status 2, one line on stderr, no traceback, in bounded time."""
    argv = _readers(tmp_path)[prog]
    for bag in _every_kind_of_damage(small_bag, tmp_path / "damaged"):
        _check_refused(_run(argv(bag), ros_env), prog, bag)


#: what refusing an input must not load: the estimators, scipy's optimisers and matplotlib, each about
#: a CPU-second of a process's start that a refusal (or --help) has no use for
HEAVY = ("scipy.optimize", "scipy.stats", "matplotlib", "gyro_monitor.esg_estimator", "gyro_monitor.compass_estimator")
#: a front end's module run as ``python -m`` would run it, then the heavy modules it loaded
_RUN_AND_LIST = f"""
import runpy, sys
sys.argv = sys.argv[1:]
try:
    runpy.run_module(sys.argv[0], run_name="__main__", alter_sys=True)
except SystemExit as exc:
    code = exc.code
print(code, ",".join(m for m in {HEAVY!r} if m in sys.modules))
"""


@pytest.mark.parametrize("argv", [
    ["gyro_sim.app.monitor", "--bag", "{empty}"],
    ["gyro_sim.app.monitor", "--help"],
    ["gyro_sim.app.stack", "--scenario", "nonexistent"],
    ["gyro_sim.app.predict", "--scenario", "nonexistent"],
    ["gyro_sim.app.sweep", "{empty}/campaign.yaml", "-o", "{empty}/out"],
    ["gyro_sim.app.plot", "bag", "{empty}", "-o", "{empty}/figure.png"],
    ["gyro_sim.app.plot", "--help"],
    ["gyro_sim.app.rig_import", "{empty}/log.csv", "--params", "examples/rig7_instrument.yaml",
     "--columns", "time=time,alpha1=outer_deg,alpha2=inner_deg", "-o", "{empty}/bag"],
], ids=lambda argv: " ".join(argv[:2]))
def test_a_refusal_loads_no_estimator(ros_env, tmp_path, argv):
    """A front end refusing its input (or printing its help) imports only what it needs for that."""
    args = [a.format(empty=tmp_path) for a in argv]
    proc = _run(["-c", _RUN_AND_LIST, *args], ros_env)
    code, _, loaded = proc.stdout.strip().splitlines()[-1].partition(" ")
    assert code == ("0" if "--help" in args else "2"), (proc.stdout[-2000:], proc.stderr[-2000:])
    assert loaded == "", f"{' '.join(args)} loaded {loaded}"


@pytest.mark.parametrize("case", ["empty_dir", "no_storage_file", "empty_storage_file", "not_mcap"])
def test_recover_refuses_what_it_cannot_recover(small_bag, ros_env, tmp_path, case):
    bag = _storage_damaged(small_bag, tmp_path / "small", case)
    proc = _run(["-m", "gyro_sim.ros.record_node", "--recover", str(bag)], ros_env)
    _check_refused(proc, "gyro_record", bag)
