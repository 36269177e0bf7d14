"""Every reliance on rclpy/rmw internals (gyro_sim/ros/internals.py), against the installed libraries.

Each test checks both halves: the workaround works, and the library still
behaves the way that makes it necessary.  When an rclpy or rmw upgrade
moves an internal, or fixes what we work around, a test here fails and
says which.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest
from support import wait_until

from gyro_sim.ros import internals


def test_parameter_overrides_are_what_ros_args_set(rclpy_node):
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    node = Node("overrides_probe", parameter_overrides=[Parameter("m21", value=0.25)])
    try:
        overrides = internals.parameter_overrides(node)
        assert set(overrides) == {"m21"} and overrides["m21"].value == 0.25
    finally:
        node.destroy_node()


def test_parameter_overrides_fail_loudly_without_the_internal():
    with pytest.raises(internals.InternalsError, match=r"Node\._parameter_overrides is gone"):
        internals.parameter_overrides(object())


def test_take_message_takes_what_is_queued(rclpy_node):
    from rclpy.node import Node
    from std_msgs.msg import Float64

    from gyro_sim.ros.qos import DATA_QOS

    node = Node("take_probe")
    try:
        sub = node.create_subscription(Float64, "/take_probe", lambda _m: None, DATA_QOS)
        pub = node.create_publisher(Float64, "/take_probe", DATA_QOS)
        # discovery is asynchronous; nothing to poll but the count
        wait_until(None, lambda: pub.get_subscription_count() >= 1, 10, "the probe's own subscription to match",
                   interval=0.01)
        for x in (1.0, 2.0, 3.0):
            pub.publish(Float64(data=x))
        got = []

        def took_three() -> bool:
            taken = internals.take_message(sub)
            if taken is not None:
                got.append(taken[0].data)
            return len(got) >= 3

        wait_until(None, took_three, 10, "the three messages published", interval=0.001)
        assert got == [1.0, 2.0, 3.0]
        assert internals.take_message(sub) is None
    finally:
        node.destroy_node()


def test_take_message_fails_loudly_without_the_internal():
    class Bare:
        handle = object()
        msg_type = raw = None

    with pytest.raises(internals.InternalsError, match=r"Subscription\.handle\.take_message is gone"):
        internals.take_message(Bare())


def test_serialize_trims_rmws_size_estimate_and_the_estimate_is_still_long():
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState

    from gyro_sim.ros.cdr import cdr_size

    msg = JointState(name=["alpha1", "alpha2"], position=[0.1, 0.2], velocity=[0.3, 0.4])
    data = internals.serialize(msg)
    assert len(data) == cdr_size(msg) and deserialize_message(data, JointState) == msg
    # what the trimming is for: if this fails, rmw returns exact sizes now and the trim can go
    assert len(serialize_message(msg)) > len(data)


_SIGNAL_PROBE = textwrap.dedent("""
    import os, signal, sys
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from gyro_sim.ros.spinning import teardown
    hits = []
    signal.signal(signal.SIGINT, lambda *_: hits.append(1))
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node("signal_probe")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    executor.spin_once(timeout_sec=0.01)
    executor.shutdown()
    teardown([node])  # destroys the node, shuts rclpy down, re-installs our handlers
    os.kill(os.getpid(), signal.SIGINT)
    print("survived", len(hits), flush=True)
""")


def test_our_signal_handler_still_runs_after_teardown(ros_env):
    """The executables' teardown keeps this process's SIGINT handler in force at the C level.

    (A run's last moments were killed by a signal once, which is why teardown re-sets the
    handlers Python records; rclpy 7.1 here does not reset them in this probe by itself.)
    """
    import os

    proc = subprocess.run([sys.executable, "-c", _SIGNAL_PROBE], capture_output=True, text=True, timeout=60,
                          env={**os.environ, **ros_env})
    assert proc.returncode == 0 and "survived 1" in proc.stdout, (proc.returncode, proc.stdout, proc.stderr)


def test_log_at_takes_any_severity_in_any_order_where_one_call_site_cannot():
    from rclpy.logging import LoggingSeverity, get_logger

    logger = get_logger("log_at_probe")
    logger.set_level(LoggingSeverity.DEBUG)
    for level in internals.LOG_LEVELS + tuple(reversed(internals.LOG_LEVELS)):
        internals.log_at(logger, level, f"log_at probe: {level}")
    with pytest.raises(ValueError, match="'fatal' is not one of debug, info, warning, error"):
        internals.log_at(logger, "fatal", "log_at probe")

    def one_call_site(level: str) -> None:
        getattr(logger, level)(f"one call site: {level}")

    one_call_site("info")
    with pytest.raises(ValueError, match="severity cannot be changed"):
        one_call_site("error")
