"""A small DDS test that test_isolation.py runs as several pytest processes at once.

Not collected by the suite (the name does not start with ``test_``); run
explicitly: ``pytest test/isolation_probe.py`` with

* ``GYRO_PROBE_DIR``: a directory shared by the probes of one experiment;
  each writes ``<pid>.ready`` when its node is up, waits until
  ``GYRO_PROBE_PEERS`` probes are ready (so their traffic overlaps in
  time), publishes for ``GYRO_PROBE_SECONDS`` and writes ``<pid>.json``;
* ``GYRO_PROBE_DOMAIN`` (optional): use this ROS domain instead of the one
  test/conftest.py claimed for this process (the control experiment: two
  probes that *should* see each other);
* ``GYRO_PROBE_COPIES`` (default 1): the test is collected that many times
  (for the pytest-xdist workers of one session, one copy each);
* ``GYRO_PROBE_MATCH`` (default 1): before publishing, wait until this many
  subscriptions (its own included) are matched to the probe's publisher, so
  that the control's count does not depend on how long discovery took on a
  loaded machine.

Every probe publishes its own token on one fixed topic and records every
token and node name it sees, so the outer test can say who saw whom.
"""

from __future__ import annotations

import json
import os
import time
import uuid
from pathlib import Path

import pytest
from support import wait_until

pytestmark = pytest.mark.ros  # DDS in this process (test/conftest.py's tiers)

TOPIC = "/gyro_isolation_probe"
RATE_HZ = 50.0


@pytest.mark.parametrize("copy", range(int(os.environ.get("GYRO_PROBE_COPIES", "1"))))
def test_publish_and_listen(copy):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    out = Path(os.environ["GYRO_PROBE_DIR"])
    peers = int(os.environ.get("GYRO_PROBE_PEERS", "1"))
    seconds = float(os.environ.get("GYRO_PROBE_SECONDS", "3"))
    if os.environ.get("GYRO_PROBE_DOMAIN"):
        os.environ["ROS_DOMAIN_ID"] = os.environ["GYRO_PROBE_DOMAIN"]
    token = f"{os.getpid()}-{uuid.uuid4().hex[:8]}"
    qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)

    seen: dict = {}
    nodes: set = set()
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node(f"isolation_probe_{os.getpid()}", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        pub = node.create_publisher(String, TOPIC, qos)

        def on_msg(msg: String) -> None:
            who = msg.data.split(":", 1)[0]
            seen[who] = seen.get(who, 0) + 1

        node.create_subscription(String, TOPIC, on_msg, qos)
        (out / f"{os.getpid()}.ready").write_text(token)
        wait_until(executor, lambda: len(list(out.glob("*.ready"))) >= peers, 60, "the other probes to start")
        match = int(os.environ.get("GYRO_PROBE_MATCH", "1"))
        wait_until(executor, lambda: pub.get_subscription_count() >= match and node.count_publishers(TOPIC) >= match,
                   60, f"{match} readers and writers to match")
        sent = 0
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            pub.publish(String(data=f"{token}:{sent}"))
            sent += 1
            end = t0 + sent / RATE_HZ
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=max(0.0, end - time.monotonic()))
            nodes.update(node.get_node_names())
        # the last messages: reliable, local; a short grace is plenty
        end = time.monotonic() + 1.0
        while time.monotonic() < end and seen.get(token, 0) < sent:
            executor.spin_once(timeout_sec=0.05)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    result = {"pid": os.getpid(), "token": token, "domain": int(os.environ["ROS_DOMAIN_ID"]),
              "discovery_range": os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE"), "sent": sent,
              "seen": seen, "nodes": sorted(nodes)}
    (out / f"{os.getpid()}.json").write_text(json.dumps(result))
    assert seen.get(token) == sent, f"a probe must receive all of its own {sent} messages, got {seen}"
