"""The README tells the truth: its commands run as written, its tables match the nodes."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time

import pytest
from support import NO_FIT_ARGS, REPO, service_result, wait_until

README = (REPO / "README.md").read_text(encoding="utf-8")
FIRST, SECOND = README.splitlines()[:2]


def _blocks(kind: str):
    return re.findall(rf"```{kind}\n(.*?)```", README, re.S)


def test_first_two_lines_are_the_main_job_and_the_test_suite():
    assert FIRST.startswith("bash scripts/setup.sh && .venv/bin/gyro_stack")
    assert SECOND == "bash scripts/setup.sh --test && .venv/bin/python -m pytest"
    ci = (REPO / ".ci" / "run").read_text().splitlines()
    assert SECOND in ci, ".ci/run must run the README's test command exactly"


@pytest.mark.ros
def test_generated_tables_are_up_to_date():
    proc = subprocess.run([sys.executable, "-m", "gyro_sim.app.docs", "--check", "README.md"], cwd=REPO,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


@pytest.fixture(scope="module")
def fresh_clone(tmp_path_factory):
    """A fresh clone of the committed tree, set up and running the main job by the README's first line."""
    clone = tmp_path_factory.mktemp("readme") / "gyro_sim"
    subprocess.run(["git", "clone", "-q", str(REPO), str(clone)], check=True, timeout=120)
    env = dict(os.environ)
    for var in ("VIRTUAL_ENV", "_ROS_WHEELS_BOOTSTRAP_COMPLETE", "LD_LIBRARY_PATH", "PYTHONPATH"):
        env.pop(var, None)  # as a new shell would have it
    env["PATH"] = ":".join(p for p in env["PATH"].split(":") if not p.startswith(str(REPO)))
    t0 = time.monotonic()
    proc = subprocess.run(["bash", "-c", FIRST], cwd=clone, env=env, capture_output=True, text=True, timeout=900)
    elapsed = time.monotonic() - t0
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    return clone, env, proc, elapsed


@pytest.mark.ros
def test_main_job_from_a_fresh_clone(fresh_clone):
    clone, _env, proc, elapsed = fresh_clone
    assert "CONVERGED" in proc.stdout
    bag = clone / "runs" / "moscow_stable_demo"
    assert (bag / "metadata.yaml").is_file() and (bag / "moscow_stable_demo_0.mcap").is_file()
    assert (clone / "runs" / "moscow_stable_demo.png").is_file()
    print(f"README line 1 (set-up and main job) took {elapsed:.0f} s")


@pytest.mark.ros
@pytest.mark.parametrize("index", range(len(_blocks("bash"))))
def test_every_bash_block_runs_as_written(fresh_clone, index):
    clone, env, _proc, _elapsed = fresh_clone
    block = _blocks("bash")[index]
    proc = subprocess.run(["bash", "-e", "-c", block], cwd=clone, env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, f"block {index}:\n{block}\n--- stdout\n{proc.stdout[-2000:]}\n--- stderr\n" \
                                 f"{proc.stderr[-3000:]}"


def test_console_blocks_only_need_a_ros_installation():
    """Commands in ```console blocks are the ROS-install ones, which cannot run here (no ros2 CLI)."""
    allowed = ("mkdir ", "cd ", "ros2 ")
    for block in _blocks("console"):
        for line in block.splitlines():
            if line.strip():
                assert line.startswith(allowed), line


def test_topic_table_matches_the_live_graph(rclpy_node, procs, tmp_path):
    """Every topic in the README's table exists with that type, publisher and QoS on a running system."""
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    from gyro_sim.topics import TOPICS, full_name

    table = [(full_name(t.name), t.type, ", ".join(t.publishers), t.qos_text) for t in TOPICS]

    # the fitted cycle off: every topic is published without it, and its refits are not what this checks
    procs.python("gyro_sim.app.monitor", *NO_FIT_ARGS, name="monitor")
    procs.python("gyro_sim.ros.record_node", "-o", str(tmp_path / "bag"), name="record")
    # a sensor term on: the optional /gyro/gimbal_truth is published too
    procs.python("gyro_sim.ros.sim_node", "--scenario", "moscow_stable", "--ros-args", "-p", "real_time_factor:=3e4",
                 "-p", "wait_for_ackers:=2", "-p", "noise_sigma_rad:=[1.0e-5, 1.0e-5]", name="sim")

    def graph():
        return dict(rclpy_node.get_topic_names_and_types())

    def complete():
        return all({i.node_name for i in rclpy_node.get_publishers_info_by_topic(t)} >= {
            p.strip() for p in publishers.split(",")} for t, _ty, publishers, _qos in table)

    wait_until(rclpy_node, complete, 60, "every topic of the table with its publishers")
    types = graph()
    for topic, type_name, publishers, qos in table:
        assert types[topic] == [type_name], topic
        infos = rclpy_node.get_publishers_info_by_topic(topic)
        names = {i.node_name for i in infos}
        assert names >= {p.strip() for p in publishers.split(",")}, (topic, names)
        for info in infos:
            if info.node_name not in publishers:
                continue
            q = info.qos_profile
            assert (q.reliability == ReliabilityPolicy.RELIABLE) == ("reliable" in qos), topic
            assert (q.durability == DurabilityPolicy.TRANSIENT_LOCAL) == ("transient local" in qos), topic


def test_parameter_tables_match_what_the_nodes_declare(rclpy_node, procs):
    from rcl_interfaces.srv import ListParameters

    from gyro_monitor.params import MONITOR_PARAMS
    from gyro_sim.params import SIM_PARAMS

    procs.python("gyro_sim.ros.sim_node", "--ros-args", "-p", "real_time_factor:=1.0", name="sim")
    procs.python("gyro_sim.app.monitor", name="monitor")
    for node, specs in (("gyro_sim", SIM_PARAMS), ("gyro_monitor", MONITOR_PARAMS)):
        client = rclpy_node.create_client(ListParameters, f"/{node}/list_parameters")
        assert client.wait_for_service(30.0), node
        answer = service_result(rclpy_node, lambda: client.call_async(ListParameters.Request()),
                                f"{node} list_parameters", timeout=30)
        declared = set(answer.result.names) - {"use_sim_time", "start_type_description_service"}
        assert declared == {s.name for s in specs}, node
        for s in specs:
            assert f"| `{s.name}` |" in README, s.name


def _scenario_rows():
    """``{scenario: verdict cell}`` of the README's scenario table."""
    section = README.split("## Scenarios", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in section.splitlines():
        m = re.match(r"\| `(\w+)` \| [^|]* \| ([^|]*) \|$", line)
        if m:
            rows[m.group(1)] = m.group(2).strip()
    return rows


def test_every_scenario_has_a_row():
    from gyro_sim.resources import scenario_names

    assert sorted(_scenario_rows()) == scenario_names()


@pytest.mark.parametrize("name", sorted(_scenario_rows()))
def test_scenario_table_says_what_the_run_prints(name, ros_env):
    """The row's verdict and every angle it quotes come out of ``gyro_stack --scenario NAME``."""
    import json

    cell = _scenario_rows()[name]
    # without a bag, which does not change what the run prints (test_stack checks the bag of moscow_stable)
    proc = subprocess.run([sys.executable, "-m", "gyro_sim.app.stack", "--scenario", name, "--json", "--quiet",
                           "--no-plot", "--no-bag"], cwd=REPO, env=ros_env, capture_output=True,
                          text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout)
    state = cell.split()[0]
    assert out["verdict"] == state, (cell, out["verdict"], out["message"])
    assert out["samples_monitored"] == out["samples_published"] > 0  # the in-process hand-over lost nothing
    pred = out.get("predicted") or {}
    figures = [out.get("rho_mean_deg")]
    figures += [c["mean_rho_deg"] for c in (pred.get("exact") or {}).get("cycles", [])]
    figures += [c["rho_deg"] for c in (pred.get("first_order") or {}).get("cycles", [])]
    for quoted in re.findall(r"(-?\d+\.\d+)°", cell):
        assert any(f is not None and abs(f - float(quoted)) <= 0.5 * 10 ** -len(quoted.split(".")[1]) + 1e-9
                   for f in figures), (name, quoted, figures)
    for side in ("north", "south"):
        if side in cell:
            assert out["values"]["attractor"] == side, (cell, out["values"]["attractor"])
    if "WARN" in cell:
        assert out["level"] == 1, (cell, out["level"])
