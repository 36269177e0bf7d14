"""The main job end to end: gyro_stack, its bag read back independently, replay and offline analysis."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from reference import MOSCOW_STABLE
from support import keep_all_qos, wait_until

from gyro_sim.model.stepper import EsgStepper, sample_period_s
from gyro_sim.ros.qos import DATA_QOS, LATCHED_QOS

pytestmark = pytest.mark.ros  # the module's run is gyro_stack as a subprocess


#: wall seconds after which a gyro_stack run is taken to hang: the README's ~15 s main job took more
#: than 180 s with three workers beside four other helpers' runs (load average 16 on 2 cores)
HANG_S = 900


def _stack(ros_env, *args, timeout=HANG_S):
    proc = subprocess.run([sys.executable, "-m", "gyro_sim.app.stack", "--quiet", *args], env=ros_env,
                          capture_output=True, text=True, timeout=timeout)
    return proc


@pytest.fixture(scope="module")
def moscow_run(tmp_path_factory):
    """One recorded moscow_stable run shared by the tests below (the README's main job)."""
    import os

    bag = tmp_path_factory.mktemp("stack") / "moscow_stable"
    proc = _stack(dict(os.environ), "--scenario", "moscow_stable", "-o", str(bag), "--json")
    assert proc.returncode == 0, proc.stderr
    return bag, json.loads(proc.stdout)


def test_moscow_stable_converges_to_the_exact_cycle(moscow_run):
    bag, result = moscow_run
    assert result["verdict"] == "CONVERGED" and result["converged"] is True
    # the full model's cycle (reference.MOSCOW_STABLE)
    assert abs(result["rho_mean_deg"] - MOSCOW_STABLE.mean_rho_deg) <= 0.05
    exact = result["predicted"]["exact"]["cycles"]
    assert len(exact) == 1 and abs(exact[0]["mean_rho_deg"] - MOSCOW_STABLE.mean_rho_deg) <= 0.005
    first = result["predicted"]["first_order"]["cycles"]
    assert abs(first[0]["rho_deg"] - MOSCOW_STABLE.first_order_rho_deg) <= 0.005
    # nothing lost: every published sample reached the monitor and the bag
    assert result["samples_published"] == result["samples_recorded"] == result["samples_monitored"] > 0
    counts = result["messages_recorded"]
    for topic in ("/clock", "/gyro/gimbal", "/gyro/spin_axis", "/gyro/cone_angle"):
        assert counts[topic] == result["samples_published"], topic
    assert result["bag"] == str(bag) and Path(result["figure"]).is_file()
    assert Path(result["figure"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_bag_reads_back_with_rosbags_and_mcap_ros2(moscow_run):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    bag, result = moscow_run
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
            counts = {c.topic: c.msgcount for c in reader.connections}
            conns = [c for c in reader.connections if c.topic == "/gyro/gimbal"]
            stamps = []
            stepper = EsgStepper(result["parameters"])  # the simulator's model, integrated here
            dt = sample_period_s(result["parameters"])
            worst = 0.0
            for conn, _t, raw in reader.messages(connections=conns):
                msg = reader.deserialize(raw, conn.msgtype)
                stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
                assert list(msg.name) == ["alpha1", "alpha2"]
                stepper.advance(dt)
                worst = max(worst, *(abs(a - b) for a, b in zip(msg.position, stepper.positions())))
    assert worst <= 1e-9  # every JointState decodes to what the simulator published
    assert counts["/gyro/gimbal"] == result["samples_published"]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)

    from mcap_ros2.reader import read_ros2_messages

    n = sum(1 for m in read_ros2_messages(str(bag / f"{bag.name}_0.mcap"), topics=["/gyro/spin_axis"]))
    assert n == result["samples_published"]


def test_offline_analysis_of_the_bag_gives_the_live_verdict(moscow_run, ros_env):
    bag, result = moscow_run
    proc = subprocess.run([sys.executable, "-m", "gyro_sim.app.monitor", "--bag", str(bag), "--json"], env=ros_env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    offline = json.loads(proc.stdout)
    assert offline["verdict"] == result["verdict"]
    assert offline["revolutions"] == result["revolutions"]
    assert abs(offline["rho_mean_deg"] - result["rho_mean_deg"]) <= 1e-9
    assert offline["samples_recorded"] == result["samples_recorded"]


def test_replay_into_a_live_monitor_gives_the_same_verdict(moscow_run, rclpy_node, procs):
    """gyro_replay -> gyro_monitor over DDS: same verdict, same mean rho to 1e-9."""
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Bool, Float64

    bag, result = moscow_run
    means = []
    converged = []
    diags = []
    rclpy_node.create_subscription(Float64, "/gyro/cone_angle_mean", lambda m: means.append(m.data), DATA_QOS)
    rclpy_node.create_subscription(Bool, "/gyro/converged", lambda m: converged.append(m.data), LATCHED_QOS)
    rclpy_node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
    monitor = procs.python("gyro_sim.app.monitor", name="monitor")
    wait_until(rclpy_node, lambda: rclpy_node.count_publishers("/gyro/ack") >= 1, 20, "the monitor")
    replay = procs.python("gyro_sim.ros.replay_node", str(bag), "--rate", "0", "--wait-for-ackers", "1",
                          "--topics", "/clock", "/gyro/gimbal", "/gyro/config", name="replay")
    wait_until(rclpy_node, lambda: replay.poll() is not None, 120, "the replay to finish")
    assert replay.returncode == 0, procs.log(replay)
    wait_until(rclpy_node, lambda: len(means) >= result["revolutions"], 20, "every revolution's mean")
    import math

    assert abs(math.degrees(means[-1]) - result["rho_mean_deg"]) <= 1e-9
    wait_until(rclpy_node, lambda: converged and converged[-1] is True, 10, "/gyro/converged = true")

    def last_state():
        for array in reversed(diags):
            for status in array.status:
                if status.name == "gyro_monitor":
                    return {kv.key: kv.value for kv in status.values}.get("state") or status.message
        return None

    wait_until(rclpy_node, lambda: last_state() is not None and "CONVERGED" in last_state().upper(), 10,
               "a CONVERGED diagnostic")
    assert monitor.poll() is None


def test_outside_subscribers_get_every_topic_and_an_acknowledger_every_sample(rclpy_node, procs, tmp_path):
    """The stack's nodes hand each other their messages directly (gyro_sim.ros.local), and every
    topic still goes out over DDS.  A subscriber in another process (this one) that
    acknowledges, as a second recorder would, holds the stack back and misses nothing:
    what it gets is what the bag holds."""
    from rosbags.highlevel import AnyReader
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64, String

    from gyro_sim.ros.flow import Acker
    from gyro_sim.stamps import stamp_ns

    node = rclpy_node
    keep_all = keep_all_qos()
    acker, stamps, cones, configs = Acker(node), [], [], []

    def on_gimbal(msg: JointState) -> None:
        stamps.append(stamp_ns(msg.header.stamp))
        acker.processed(stamps[-1])

    node.create_subscription(JointState, "/gyro/gimbal", on_gimbal, DATA_QOS)
    node.create_subscription(Float64, "/gyro/cone_angle", lambda m: cones.append(m.data), keep_all)
    node.create_subscription(String, "/gyro/config", configs.append, LATCHED_QOS)
    bag = tmp_path / "bag"
    stack = procs.python("gyro_sim.app.stack", "--scenario", "moscow_stable", "--revolutions", "4", "--json",
                         "--quiet", "--no-plot", "-o", str(bag), "--set", "wait_for_ackers=1", name="stack")
    wait_until(node, lambda: stack.poll() is not None, 120, "gyro_stack to finish")
    assert stack.returncode == 0, procs.log(stack)
    result = json.loads(procs.log(stack, "out"))
    published = result["samples_published"]
    assert published == 4 * 360 and result["samples_recorded"] == published
    wait_until(node, lambda: len(cones) >= published, 20, "every cone angle")
    with AnyReader([bag]) as reader:
        def decoded(topic):
            conns = [c for c in reader.connections if c.topic == topic]
            return [reader.deserialize(raw, c.msgtype) for c, _t, raw in reader.messages(connections=conns)]

        bag_stamps = [stamp_ns(m.header.stamp) for m in decoded("/gyro/gimbal")]
        bag_cones = [m.data for m in decoded("/gyro/cone_angle")]
        (bag_config,) = decoded("/gyro/config")
    assert stamps == bag_stamps and len(stamps) == published  # every sample, in order, once
    assert cones == bag_cones  # the monitor's outputs too, bit for bit
    assert configs and configs[-1].data == bag_config.data


@pytest.mark.parametrize("args,message", [
    (["--scenario", "nowhere"], "unknown scenario 'nowhere'"),
    (["--revolutions", "0"], "--revolutions must be a positive"),
    (["--revolutions", "many"], "invalid int value: 'many'"),
    (["--set", "m21=fast"], "m21 must be a number"),
    (["--set", "m77=1"], "unknown parameter 'm77'"),
    (["--set", "tolerance_deg=-1"], "tolerance_deg must be >="),
    (["--scenario", "moscow_stable", "--params", "x.yaml"], "not allowed with argument"),
])
def test_bad_input_is_one_line_and_exit_2(ros_env, args, message):
    proc = _stack(ros_env, *args, timeout=60)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and lines[0].startswith("gyro_stack: error:"), proc.stderr


def test_an_existing_bag_directory_is_refused(ros_env, tmp_path):
    (tmp_path / "taken").mkdir()
    proc = _stack(ros_env, "-o", str(tmp_path / "taken"), timeout=60)
    assert proc.returncode == 2 and "already exists" in proc.stderr


@pytest.mark.parametrize("alpha0_deg,attractor", [(150.0, "south"), (100.0, "north"), (-100.0, "north"),
                                                  (-135.0, "south")])
def test_gyrocompass_starts_on_both_sides_of_a_separatrix(ros_env, alpha0_deg, attractor):
    """Seed 002 at the equator, T > T': the separatrices alpha = +-arccos(-k / Gamma w) = +-120 deg
    split the north and south basins; live runs end at the predicted equilibrium."""
    proc = _stack(ros_env, "--scenario", "gyrocompass_equator_17h", "--set", f"alpha0_deg={alpha0_deg}",
                  "--revolutions", "12", "--no-bag", "--json")
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    separatrix = result["predicted"]["separatrix_alpha_deg"]
    assert sorted(round(a, 6) for a in separatrix) == [-120.0, 120.0]
    assert result["verdict"] == "CONVERGED", result["message"]
    assert result["values"]["attractor"] == attractor
    assert attractor in result["message"]


#: run_stack with a RunTrace, its figure drawn from the live run, then gyro_plot's figure of the
#: same bag (the offline monitor): each drawn artist's data as JSON (``gid: [[x...], [y...]], ...``)
FIGURES_OF_A_RUN = """
import json, sys
from pathlib import Path
import numpy as np
from gyro_sim.app.plot import RunTrace, plot_bag, plot_run
from gyro_sim.app.stack import run_stack
from gyro_sim.params import load_params_file, resolve
from gyro_sim.resources import scenario_file

def drawn(fig):
    out = {}
    for ax in fig.axes:
        for artist in ax.get_children():
            gid = artist.get_gid() if hasattr(artist, "get_gid") else None
            if gid and hasattr(artist, "get_ydata"):
                out.setdefault(gid, []).append([np.asarray(artist.get_xdata(), float).tolist(),
                                                np.asarray(artist.get_ydata(), float).tolist()])
    return out

if __name__ == "__main__":  # the fit's worker process imports this module
    bag = Path(sys.argv[1])
    values = resolve(dict(load_params_file(scenario_file(sys.argv[2])), discovery_wait_s=0.0))
    trace = RunTrace()
    result = run_stack(values, {}, bag, int(sys.argv[3]), observe=trace)
    trace.bag = bag
    live = plot_run(result, trace, bag.name)
    offline = plot_bag(bag)
    print(json.dumps({"samples": len(trace.t_ns), "samples_monitored": result["samples_monitored"],
                      "adev": (result["fitted_cycle"] or {}).get("residual_adev") or [],
                      "live": drawn(live), "live_title": live.get_suptitle(),
                      "bag": drawn(offline), "bag_title": offline.get_suptitle()}))
"""


@pytest.mark.parametrize("scenario,revolutions", [("moscow_stable", 6), ("gyrocompass_equator_17h", 3)])
def test_the_run_figure_is_gyro_plots_figure_of_its_bag(ros_env, tmp_path, scenario, revolutions):
    """gyro_stack draws its figure from what its live monitor saw: every sample it took and its
    result, with no second analysis of the bag; gyro_plot bag draws the same from the bag."""
    script = tmp_path / "figures.py"
    script.write_text(FIGURES_OF_A_RUN)
    proc = subprocess.run([sys.executable, str(script), str(tmp_path / "bag"), scenario, str(revolutions)],
                          env=ros_env, capture_output=True, text=True, timeout=HANG_S)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.splitlines()[-1])
    assert out["samples"] == out["samples_monitored"] > 0
    live, bag = out["live"], out["bag"]
    assert sorted(live) == sorted(bag) and live, (sorted(live), sorted(bag))
    for gid in live:
        for (x1, y1), (x2, y2) in zip(live[gid], bag[gid], strict=True):
            assert x1 == x2, gid
            if gid.startswith("adev"):  # the residuals of the run's own fit, as its result says
                assert y1 == out["adev"][int(gid[-1]) - 1]["adev_rad"], gid
            else:  # the fitted cycle: the run's last fit and an offline refit (the same optimum)
                assert np.allclose(y1, y2, rtol=0.0, atol=1e-6 if gid.startswith("fitted") else 0.0), gid
    assert out["live_title"] == out["bag_title"]
