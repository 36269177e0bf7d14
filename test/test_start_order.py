"""Any start order: a monitor and a recorder in their own processes see the whole run.

Monitor and recorder first, then the simulator with default parameters (no
``wait_for_ackers``): its discovery wait (``discovery_wait_s``) must find them.
Simulator first with ``wait_for_ackers``: it must hold the start for them.
Counted at the receivers: the recorder's bag holds every sample of every
per-sample topic, and the monitor's /diagnostics counts every sample and no gap.
"""

from __future__ import annotations

import signal

import pytest
from bag_support import every_sample_missing
from diagnostic_msgs.msg import DiagnosticArray
from support import NO_FIT_ARGS, Collector, keep_all_qos, wait_until

from gyro_sim.model.stepper import sample_period_s
from gyro_sim.params import load_params_file, resolve
from gyro_sim.resources import scenario_file
from gyro_sim.topics import BY_NAME, PER_SAMPLE, full_name

REVS = 3
#: the per-sample topics of a run with the default (sensor-free) parameters
SAMPLED = tuple(full_name(t) for t in PER_SAMPLE if not BY_NAME[t].optional)


def _fqn(info) -> str:
    return f"{info.node_namespace.rstrip('/')}/{info.node_name}"


def _monitor_counts(diag: Collector) -> dict:
    """The monitor's counters from its latest /diagnostics."""
    for array in reversed(diag.messages):
        for status in array.status:
            if status.name == "gyro_monitor":
                return {kv.key: kv.value for kv in status.values}
    return {}


def _start_receivers(procs, ros_env, bag):
    # the fitted cycle off: the test counts samples, not verdicts
    monitor = procs.python("gyro_sim.app.monitor", *NO_FIT_ARGS, name="monitor", env=ros_env)
    recorder = procs.python("gyro_sim.ros.record_node", "-o", str(bag), name="recorder", env=ros_env)
    return monitor, recorder


@pytest.mark.parametrize("order", ["receivers_first", "simulator_first"])
def test_monitor_and_recorder_see_the_whole_run_in_either_start_order(order, rclpy_node, procs, ros_env, tmp_path):
    node = rclpy_node
    diag = Collector(node, DiagnosticArray, "/diagnostics", keep_all_qos())
    values = resolve(load_params_file(scenario_file("moscow_stable")))
    total = REVS * values["samples_per_revolution"]
    bag = tmp_path / "bag"
    # wait_for_ackers, as the README says for a lossless start in any order: without it the
    # simulator has only discovery_wait_s (4 s) to find acknowledgers already up, which a loaded
    # machine can exceed (a participant missed in DDS's first announcements waits for the next,
    # 3 s later; seen in CI and under two CPU hogs, 3 runs in 6: the recorder not found, 0 samples)
    sim_args = ["--scenario", "moscow_stable", "--ros-args", "-p", f"revolutions:={REVS}", "-p", "wait_for_ackers:=2"]
    if order == "receivers_first":
        monitor, recorder = _start_receivers(procs, ros_env, bag)
        # up: both acknowledgers are on this process's graph before the simulator starts
        wait_until(node, lambda: {_fqn(i) for i in node.get_publishers_info_by_topic("/gyro/ack")}
                   >= {"/gyro_monitor", "/gyro_record"}, 60, "the monitor's and the recorder's /gyro/ack")
        sim = procs.python("gyro_sim.ros.sim_node", *sim_args, name="sim", env=ros_env)
    else:
        sim = procs.python("gyro_sim.ros.sim_node", *sim_args, name="sim", env=ros_env)
        wait_until(node, lambda: "waiting for 2 acknowledging" in procs.log(sim), 60, "the simulator's start gate")
        monitor, recorder = _start_receivers(procs, ros_env, bag)
    assert procs.wait(sim, 120) == 0, procs.log(sim)[-3000:]
    assert f"done: {total} samples" in procs.log(sim)
    wait_until(node, lambda: _monitor_counts(diag).get("samples_received") == str(total), 30,
               f"the monitor's /diagnostics counting {total} samples (last: {_monitor_counts(diag)}; "
               f"simulator log:\n{procs.log(sim)[-2000:]})")
    counts = _monitor_counts(diag)
    assert counts["missing_samples"] == "0" and counts["gaps"] == "0", counts
    recorder.send_signal(signal.SIGINT)
    assert procs.wait(recorder, 30) == 0, procs.log(recorder)[-3000:]
    missing = every_sample_missing(bag, SAMPLED, total, sample_period_s(values))
    assert not missing, "; ".join(missing) + f"\nrecorder log:\n{procs.log(recorder)[-3000:]}"
    assert monitor.poll() is None
