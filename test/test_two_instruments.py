"""Two instruments on one ROS graph, as real processes and the real ``ros2 launch`` (issue 21).

One instrument runs as separate processes (``ros2 run ... --ros-args -r __ns:=/esg1``), the other
with ``ros2 launch gyro_sim gyro_stack.launch.py namespace:=esg2 publish_clock:=false``, with
different torques and sample grids; a third recorder (in ``/lab``) records both instruments'
samples into one bag.  One run (a module fixture) serves the tests: the graph,
each bag, each bag's offline verdict, the refusal of the two-instrument bag, and replay of one
instrument's bag under another namespace.  The ros2 tools come as in test_ros2_tools.py.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from bag_support import every_sample_missing
from support import wait_until
from test_ros2_tools import TOOL_TIMEOUT_S, Tools, ros2_env, ros2_tools  # noqa: F401 - fixtures

from gyro_sim.model.stepper import sample_period_s
from gyro_sim.params import load_params_file, resolve
from gyro_sim.recording import BagReader
from gyro_sim.resources import scenario_file
from gyro_sim.ros.flow import UNKNOWN_NODE
from gyro_sim.topics import TOPICS, full_name, instrument_namespaces

pytestmark = pytest.mark.ros

REVS = 3
#: (namespace, samples_per_revolution, m21, m22): different grids and torques
INSTRUMENTS = (("/esg1", 48, 0.1, 0.1), ("/esg2", 36, 0.15, 0.1))
#: samples per wall second each simulator is paced at: runs of several seconds, long enough to see the graph
RATE_HZ = 20.0
REPO = Path(__file__).resolve().parent.parent


def _params(path: Path, spr: int, m21: float, m22: float) -> dict:
    values = load_params_file(scenario_file("moscow_stable"))
    values.update(samples_per_revolution=spr, m21=m21, m22=m22, revolutions=REVS)
    dt_s = sample_period_s(resolve(values))
    values["real_time_factor"] = RATE_HZ * dt_s
    # any namespace, as the package's scenarios name their section
    path.write_text(yaml.safe_dump({"/**/gyro_sim": {"ros__parameters": values}}))
    return {"dt_s": dt_s, "total": REVS * spr, "params": path}


def _watch_graph(want: set, running, timeout_s: float) -> dict:
    """Topic -> the fully qualified names of every node seen publishing it, over the whole run:
    until every topic of ``want`` has been seen with a publisher and ``running()`` is false."""
    import rclpy

    rclpy.init()
    node = rclpy.create_node("two_instruments_probe")
    seen: dict = {}
    try:
        def done() -> bool:
            for name, _types in node.get_topic_names_and_types():
                # (a publisher whose node name is not discovered yet has a placeholder name: skipped)
                seen.setdefault(name, set()).update(f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                                                    for i in node.get_publishers_info_by_topic(name)
                                                    if i.node_name != UNKNOWN_NODE)
            return all(seen.get(t) for t in want) and not running()

        wait_until(None, done, timeout_s, "every instrument topic on the graph and the runs' end "
                   f"(not seen: {sorted(t for t in want if not seen.get(t))})")
        return {name: sorted(nodes) for name, nodes in seen.items()}
    finally:
        node.destroy_node()
        rclpy.shutdown()


def _offline(bag: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gyro_sim.app.monitor", "--bag", str(bag), "--json", *args],
                          capture_output=True, text=True, timeout=300, cwd=REPO)


def _predicted_exact(params: Path) -> object:
    out = subprocess.run([sys.executable, "-m", "gyro_sim.app.predict", "--params", str(params), "--json"],
                         capture_output=True, text=True, timeout=300, cwd=REPO, check=True)
    return json.loads(out.stdout)["exact"]


@pytest.fixture(scope="module")
def run(ros2_env, tmp_path_factory):  # noqa: F811 - the imported fixture
    tmp = tmp_path_factory.mktemp("two_instruments")
    tools = Tools(ros2_env, tmp)
    try:
        inst = {ns: _params(tmp / f"{ns[1:]}.yaml", spr, m21, m22) for ns, spr, m21, m22 in INSTRUMENTS}
        bags = {ns: tmp / f"bag_{ns[1:]}" for ns in inst}
        both = tmp / "bag_both"
        ns1 = ["--ros-args", "-r", "__ns:=/esg1"]
        # the first instrument as separate processes, its monitor and recorder first (the natural start)
        mon1 = tools.start("mon1", "run", "gyro_sim", "gyro_monitor", *ns1)
        rec1 = tools.start("rec1", "run", "gyro_sim", "gyro_record", "-o", str(bags["/esg1"]), *ns1)
        both_rec = tools.start("rec_both", "run", "gyro_sim", "gyro_record", "-o", str(both),
                               *(full_name(t, ns) for ns in inst for t in ("gyro/gimbal", "gyro/config")),
                               "--ros-args", "-r", "__ns:=/lab")  # a third namespace: nothing of it on /gyro/*
        sim1 = tools.start("sim1", "run", "gyro_sim", "gyro_sim", *ns1, "--params-file",
                           str(inst["/esg1"]["params"]), "-p", "wait_for_ackers:=2")
        # the second with the launch file, leaving /clock to the first
        launch = tools.start("launch2", "launch", "gyro_sim", "gyro_stack.launch.py", "namespace:=esg2",
                             "publish_clock:=false", f"params_file:={inst['/esg2']['params']}",
                             f"bag:={bags['/esg2']}")
        published = {full_name(t.name, ns) for t in TOPICS for ns in inst
                     if not t.optional and not t.name.startswith("/")}
        graph = _watch_graph(published | {"/clock"}, lambda: sim1.poll() is None or launch.poll() is None,
                             3 * TOOL_TIMEOUT_S)
        assert tools.wait(sim1, 3 * TOOL_TIMEOUT_S) == 0, tools.log(sim1)[-3000:]
        for proc in (mon1, rec1):
            assert tools.interrupt(proc, 60) == 0, tools.log(proc)[-3000:]
        assert tools.wait(launch, 3 * TOOL_TIMEOUT_S) == 0, tools.log(launch)[-4000:]
        assert tools.interrupt(both_rec, 60) == 0, tools.log(both_rec)[-3000:]
        yield {"tools": tools, "tmp": tmp, "inst": inst, "bags": bags, "both": both, "graph": graph,
               "logs": {"sim1": tools.log(sim1), "launch": tools.log(launch)}}
    finally:
        tools.stop_all()


def test_two_instruments_share_a_graph_each_under_its_namespace_with_one_clock(run):
    graph, inst = run["graph"], run["inst"]
    assert not [t for t in graph if t.startswith("/gyro/")], sorted(graph)
    assert graph["/clock"] == ["/esg1/gyro_sim"]
    for ns in inst:
        assert graph[full_name("gyro/gimbal", ns)] == [f"{ns}/gyro_sim"]
        assert graph[full_name("gyro/cone_angle", ns)] == [f"{ns}/gyro_monitor"]
        assert sorted(graph[full_name("gyro/ack", ns)]) == [f"{ns}/gyro_monitor", f"{ns}/gyro_record"]
    # both runs ended by themselves, each with its own grid
    assert f"done: {inst['/esg1']['total']} samples" in run["logs"]["sim1"]
    assert f"done: {inst['/esg2']['total']} samples" in run["logs"]["launch"]


def test_each_bag_holds_its_own_instrument_whole_and_nothing_of_the_other(run):
    for ns, bag in run["bags"].items():
        info = run["inst"][ns]
        own = [full_name(t, ns) for t in ("gyro/gimbal", "gyro/spin_axis", "gyro/cone_angle")]
        missing = every_sample_missing(bag, own[:2], info["total"], info["dt_s"])
        assert not missing, (ns, missing)
        with BagReader(bag) as reader:
            assert instrument_namespaces(reader.topics) == [ns], sorted(reader.topics)
            cones = sum(1 for _ in reader.messages([own[2]]))
        assert cones == info["total"], (ns, cones)  # one cone angle per sample: the monitor's output recorded whole


def test_each_bags_offline_verdict_is_its_own_exact_cycle(run):
    exact = {}
    for ns, bag in run["bags"].items():
        out = _offline(bag)
        assert out.returncode == 0, out.stderr
        summary = json.loads(out.stdout)
        assert summary["namespace"] == ns and summary["samples_recorded"] == run["inst"][ns]["total"]
        exact[ns] = summary["predicted"]["exact"]
        assert exact[ns] == _predicted_exact(run["inst"][ns]["params"])
    assert exact["/esg1"] != exact["/esg2"]


def test_a_bag_of_two_instruments_is_read_only_with_namespace(run):
    out = _offline(run["both"])
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr == (f"gyro_monitor: error: {run['both']}: 2 instruments in this bag, in namespaces "
                          "/esg1, /esg2: give one with --namespace NS\n")
    picked = _offline(run["both"], "--namespace", "esg2")
    assert picked.returncode == 0, picked.stderr
    assert json.loads(picked.stdout)["namespace"] == "/esg2"


def test_replay_under_another_namespace_with_clock_from_its_own_samples(run):
    """The second instrument's bag holds the first's /clock (global); played under /esg3, /clock
    comes from the second instrument's own sample stamps, and a recorder there gets it all."""
    tools, tmp, info = run["tools"], run["tmp"], run["inst"]["/esg2"]
    bag3 = tmp / "bag_esg3"
    ns3 = ["--ros-args", "-r", "__ns:=/esg3"]
    rec = tools.start("rec3", "run", "gyro_sim", "gyro_record", "-o", str(bag3), *ns3)
    play = tools.start("replay", "run", "gyro_sim", "gyro_replay", str(run["bags"]["/esg2"]), "--rate", "0",
                       "--namespace", "esg3", "--wait-for-ackers", "1")
    assert tools.wait(play, 3 * TOOL_TIMEOUT_S) == 0, tools.log(play)[-3000:]
    assert tools.interrupt(rec, 60) == 0, tools.log(rec)[-3000:]
    sampled = ["/clock", "/esg3/gyro/gimbal", "/esg3/gyro/spin_axis"]
    missing = every_sample_missing(bag3, sampled, info["total"], info["dt_s"])
    assert not missing, missing
    with BagReader(bag3) as reader:
        assert instrument_namespaces(reader.topics) == ["/esg3"]
    out = _offline(bag3)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["predicted"]["exact"] == _predicted_exact(info["params"])
