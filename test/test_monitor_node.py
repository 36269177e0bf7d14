"""The real simulator node and the real monitor node in subprocesses, checked over DDS.

Isolation: this pytest process's claimed ROS domain and localhost discovery
(test/conftest.py); the subprocesses get the same environment.  The probe
node subscribes before the simulator starts; the simulator waits for the
acknowledgements of the monitor (and of the probe, where it counts every
cone angle), so no sample is lost.
"""

from __future__ import annotations

import math
import re

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Log
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from reference import MOSCOW_STABLE
from std_msgs.msg import Bool, Float64
from support import Collector, keep_all_qos, wait_until
from visualization_msgs.msg import Marker, MarkerArray

from gyro_sim.ros.qos import LATCHED_QOS

#: the probe keeps everything: the monitor publishes as fast as the simulator runs
ALL = keep_all_qos()
REVS = 30


def diag_values(array: DiagnosticArray):
    (status,) = [s for s in array.status if s.name == "gyro_monitor"]
    return status, {kv.key: kv.value for kv in status.values}


def test_monitor_converges_live_on_moscow_stable(rclpy_node, procs, ros_env):
    node = rclpy_node
    cone = Collector(node, Float64, "/gyro/cone_angle", ALL, then=lambda _m: ack())
    # The probe takes part in the flow control too: it acknowledges a sample once it also
    # holds the monitor's cone angle for it, so the monitor's keep-last(1000) writer can
    # never get a thousand messages ahead of the probe (it would overwrite them).
    from sensor_msgs.msg import JointState

    from gyro_sim.ros.flow import Acker
    from gyro_sim.ros.qos import DATA_QOS
    from gyro_sim.stamps import stamp_ns

    acker, gimbal_stamps = None, []

    def ack() -> None:
        # the count said, not one per new stamp: with a second reader of /gyro/cone_angle beside
        # the collector's (it was so), either could take a cone angle first, n could grow by 2 in
        # one call, and the acks fell a sample short (the simulator once waited for the 10,800th
        # of 10,799 acked, and exited 3)
        n = min(len(gimbal_stamps), len(cone.messages))
        if n and acker is not None:
            acker.processed(gimbal_stamps[n - 1], n)

    node.create_subscription(JointState, "/gyro/gimbal", lambda m: (gimbal_stamps.append(stamp_ns(m.header.stamp)),
                                                                    ack()), DATA_QOS)
    mean = Collector(node, Float64, "/gyro/cone_angle_mean", ALL)
    conv = Collector(node, Bool, "/gyro/converged", LATCHED_QOS)
    diag = Collector(node, DiagnosticArray, "/diagnostics", ALL)
    markers = Collector(node, MarkerArray, "/gyro/markers", ALL)
    # Counting cone angles against samples needs the first cone angle too.  A reader matched
    # on our side is not yet matched on the monitor's (it may publish its first 200 cone
    # angles to nobody: CI once stalled so), so the probe joins the flow control only once
    # the monitor's first log line reaches it on the latched /rosout: the monitor's
    # participant has then matched the readers this node announced alongside.
    rosout = Collector(node, Log, "/rosout", QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                                                        reliability=ReliabilityPolicy.RELIABLE,
                                                        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    monitor = procs.python("gyro_sim.app.monitor", name="monitor", env=ros_env)
    wait_until(node, lambda: any(m.name == "gyro_monitor" for m in rosout.messages)
               and cone.sub.get_publisher_count() >= 1, 30, "the monitor's first log line on /rosout")
    acker = Acker(node)
    sim = procs.python("gyro_sim.ros.sim_node", "--ros-args", "--params-file", "config/moscow_stable.yaml",
                       "-p", f"revolutions:={REVS}", "-p", "wait_for_ackers:=2", name="sim", env=ros_env)
    try:
        wait_until(node, lambda: sim.poll() is not None, 180, "the simulator to finish")
    except AssertionError as exc:
        raise AssertionError(f"{exc}; the probe holds {len(gimbal_stamps)} samples and {len(cone.messages)} "
                             f"cone angles; simulator:\n{procs.log(sim)[-1500:]}\nmonitor:\n"
                             f"{procs.log(monitor)[-1500:]}") from None
    assert sim.returncode == 0, procs.log(sim)
    published = REVS * 360
    assert f"done: {published} samples" in procs.log(sim)
    wait_until(node, lambda: len(cone.messages) >= published, 30, "every cone angle")
    # the last revolution's diagnostics come before the last samples: wait for a 1 s tick with them all
    wait_until(node, lambda: diag.messages and diag_values(diag.messages[-1])[1].get("samples_used") == str(published),
               30, "diagnostics after the last sample")
    assert len(cone.messages) == published  # one per sample, none lost or doubled
    assert monitor.poll() is None  # still running, waiting for more

    status, values = diag_values(diag.messages[-1])
    assert status.level == b"\x00" and values["state"] == "CONVERGED"
    assert status.message.startswith("converged: mean rho 38.3")
    assert float(values["rho_mean_deg"]) == pytest.approx(MOSCOW_STABLE.mean_rho_deg, abs=0.05)
    assert float(values["exact_rho_deg"]) == pytest.approx(MOSCOW_STABLE.mean_rho_deg, abs=5e-4)
    assert float(values["first_order_gap_deg"]) == pytest.approx(MOSCOW_STABLE.first_order_gap_deg, abs=2e-3)
    assert values["samples_used"] == str(published) and values["revolutions"] == "28"
    assert all(a.header.stamp.sec > 0 for a in diag.messages)  # sim time, never zero

    assert conv.messages[-1].data is True
    assert [m.data for m in conv.messages] == [False, True]  # on change only
    # cone angles in rad; one mean per revolution, the last within tolerance of the exact cycle
    assert math.degrees(cone.messages[-1].data) == pytest.approx(float(values["rho_deg"]), abs=1e-8)
    assert len(mean.messages) == 28
    assert math.degrees(mean.messages[-1].data) == pytest.approx(float(values["rho_mean_deg"]), abs=1e-8)

    last = markers.messages[-1].markers
    assert {m.header.frame_id for m in last} == {"earth"}
    kinds = [m.type for m in last if m.action == Marker.ADD]
    assert kinds.count(Marker.ARROW) == 2 and Marker.LINE_STRIP in kinds
    circle = next(m for m in last if m.type == Marker.LINE_STRIP)
    assert math.degrees(math.acos(circle.points[0].z)) == pytest.approx(MOSCOW_STABLE.mean_rho_deg, abs=5e-4)


def test_late_monitor_learns_the_configuration_and_own_parameters_override(rclpy_node, procs, ros_env):
    """The simulator starts first (it waits for an acknowledging subscriber); the monitor comes
    later and still gets the latched /gyro/config.  Its own -p mc2 overrides the configuration's.

    polar_focus's torques (m11 .. mc2 all non-zero, unlike the defaults) show in section 8's
    centre: alpha1c = mc1 + m21 cos phi - m22 sin 2 phi from the configuration (1.1178 deg),
    alpha2c = mc2 - m11 cos phi + m12 sin 2 phi with the monitor's mc2 = -0.03 (-2.4744 deg;
    the file's -0.01 would give -1.3284 deg)."""
    node = rclpy_node
    diag = Collector(node, DiagnosticArray, "/diagnostics", ALL)
    sim = procs.python("gyro_sim.ros.sim_node", "--ros-args", "--params-file", "config/polar_focus.yaml",
                       "-p", "revolutions:=3", "-p", "wait_for_ackers:=1", name="sim", env=ros_env)
    wait_until(node, lambda: "waiting for 1 acknowledging" in procs.log(sim), 30, "the simulator to wait")
    monitor = procs.python("gyro_sim.app.monitor", "--ros-args", "-p", "mc2:=-0.03", "-p", "tolerance_deg:=0.2",
                           name="monitor", env=ros_env)
    wait_until(node, lambda: sim.poll() is not None, 120, "the simulator to finish")
    used = lambda: diag_values(diag.messages[-1])[1].get("samples_used") if diag.messages else None  # noqa: E731
    try:
        wait_until(node, lambda: used() == "1080", 30, "diagnostics after the last sample")
    except AssertionError as exc:
        raise AssertionError(f"{exc}; last samples_used {used()!r}; {len(diag.messages)} diagnostics; "
                             f"{diag_values(diag.messages[-1])[1] if diag.messages else None}; monitor:\n"
                             + procs.log(monitor)[-2000:]) from None
    status, values = diag_values(diag.messages[-1])
    phi = math.radians(55.8)
    a1c = 0.01 + 0.05 * math.cos(phi) - 0.02 * math.sin(2 * phi)
    a2c = -0.03 - 0.04 * math.cos(phi) + 0.01 * math.sin(2 * phi)  # m11 = 0.04 from the file
    assert float(values["theory_alpha1c_deg"]) == pytest.approx(math.degrees(a1c), abs=1e-8)
    assert float(values["theory_alpha2c_deg"]) == pytest.approx(math.degrees(a2c), abs=1e-8)
    assert values["state"] == "POLAR_FOCUS" and status.level == b"\x00"


def test_a_bad_configuration_after_a_good_one_is_refused_and_the_monitor_goes_on(rclpy_node, procs, ros_env):
    """The monitor logs at several severities from one place (its session's ``log``): "monitoring
    the esg model" (info), then "ignoring /gyro/config" (error) for a configuration that is not
    YAML, then "configuration changed" (info) for a good one.  rclpy's logger refuses a second
    severity from one call site (ValueError), which once killed the monitor on its first error
    line; here it stays up, says each, and takes the good configuration."""
    from std_msgs.msg import String

    from gyro_sim.params import config_yaml, resolve

    node = rclpy_node
    pub = node.create_publisher(String, "/gyro/config", LATCHED_QOS)
    monitor = procs.python("gyro_sim.app.monitor", "--ros-args", "-p", "config_timeout_s:=0.5",
                           name="monitor", env=ros_env)
    log = lambda: procs.log(monitor)  # noqa: E731
    wait_until(node, lambda: "monitoring the esg model from defaults" in log(), 60, "the monitor on its defaults")
    # a late joiner's latched message can come before the reader has matched: publish until it is taken
    refused = re.compile(r"\[ERROR\] \[[\d.]+\] \[gyro_monitor\]: "
                         r"ignoring /gyro/config: /gyro/config is not valid YAML")
    wait_until(node, lambda: pub.publish(String(data="gyro_sim: [not yaml")) or refused.search(log())
               or monitor.poll() is not None, 30, "the bad configuration refused")
    assert monitor.poll() is None and refused.search(log()), log()[-3000:]
    taken = "[INFO]", "[gyro_monitor]: configuration changed: m21=0.02"
    wait_until(node, lambda: pub.publish(String(data=config_yaml(resolve({"m21": 0.02}))))
               or all(w in log() for w in taken) or monitor.poll() is not None, 30, "the good configuration taken")
    assert monitor.poll() is None, log()[-3000:]
    assert all(w in log() for w in taken), log()[-3000:]
    assert "Traceback" not in log() and "ValueError" not in log(), log()[-3000:]
