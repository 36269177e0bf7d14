"""``gyro_stack --foxglove``: the live view, end to end, with a plain WebSocket client.

The client is the ``websockets`` package speaking the Foxglove WebSocket
protocol by hand (subprotocol ``foxglove.sdk.v1``): serverInfo, the
advertisement of ``/gyro/gimbal`` with its ``ros2msg`` schema and ``cdr``
encoding, a subscription whose binary messages are decoded with the
advertised schema (rosbags builds the types from the schema text: none of
our code), sim time, getParameters, and a refused and an accepted
setParameters, whose effect the simulator's next ``/gyro/config`` shows.
"""

from __future__ import annotations

import asyncio
import json
import re
import struct
import sys
import time

import pytest
import yaml
from support import wait_until

from gyro_sim.errors import ParamsError
from gyro_sim.ros.live_view import parse_address

websockets = pytest.importorskip("websockets", reason="the test client needs the websockets package")

SUBPROTOCOL = "foxglove.sdk.v1"
OP_MESSAGE_DATA, OP_TIME = 0x01, 0x02


@pytest.mark.parametrize("text,expected", [
    ("8765", ("127.0.0.1", 8765)), ("0.0.0.0:9000", ("0.0.0.0", 9000)), ("[::1]:0", ("::1", 0)),
    ("localhost:1", ("localhost", 1)),
])
def test_addresses(text, expected):
    assert parse_address(text) == expected


@pytest.mark.parametrize("text,match", [("http", "the port must be a number"), ("1:99999", "0..65535"),
                                        ("[::1]9", r"\[HOST\]:PORT"), (":80", "0..65535")])
def test_bad_addresses(text, match):
    with pytest.raises(ParamsError, match=match):
        parse_address(text)


class Client:
    """A Foxglove WebSocket client: JSON ops in, binary frames sorted by opcode."""

    def __init__(self, ws):
        self.ws = ws
        self.ops: dict = {}
        self.data: list = []
        self.times: list = []

    async def pump(self, until, timeout: float, what: str):
        deadline = time.monotonic() + timeout
        while not until():
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}; ops seen: "
                                     f"{ {k: len(v) for k, v in self.ops.items()} }")
            try:
                frame = await asyncio.wait_for(self.ws.recv(), timeout=min(left, 1.0))
            except asyncio.TimeoutError:
                continue
            if isinstance(frame, bytes):
                if frame[0] == OP_MESSAGE_DATA:
                    sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
                    self.data.append((sub_id, log_time, frame[13:]))
                elif frame[0] == OP_TIME:
                    self.times.append(struct.unpack_from("<Q", frame, 1)[0])
            else:
                msg = json.loads(frame)
                self.ops.setdefault(msg["op"], []).append(msg)

    async def send(self, **msg):
        await self.ws.send(json.dumps(msg))


def _channels(client: Client) -> dict:
    return {ch["topic"]: ch for adv in client.ops.get("advertise", []) for ch in adv["channels"]}


def test_a_foxglove_client_sees_the_run_and_sets_parameters(procs, ros_env):
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    proc = procs.start([sys.executable, "-m", "gyro_sim.app.stack", "--scenario", "moscow_stable", "--no-bag",
                        "--foxglove", "127.0.0.1:0", "--set", "real_time_factor=20000", "--set",
                        "hold_revolutions=1000000", "--revolutions", "50", "--quiet"], "stack", env=ros_env)

    def address():
        assert proc.poll() is None, procs.log(proc)
        return re.search(r"Foxglove live view on (ws://127\.0\.0\.1:\d+)", procs.log(proc))

    wait_until(None, address, 90, "the live-view address in gyro_stack's log")
    url = address().group(1)

    async def session():
        async with websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None) as ws:
            assert ws.subprotocol == SUBPROTOCOL
            c = Client(ws)
            await c.pump(lambda: "serverInfo" in c.ops and "/gyro/gimbal" in _channels(c)
                         and "/gyro/config" in _channels(c), 60, "serverInfo and the advertisements")
            info = c.ops["serverInfo"][0]
            assert {"time", "parameters"} <= set(info["capabilities"])
            channels = _channels(c)
            gimbal, config = channels["/gyro/gimbal"], channels["/gyro/config"]
            assert (gimbal["encoding"], gimbal["schemaEncoding"], gimbal["schemaName"]) == \
                ("cdr", "ros2msg", "sensor_msgs/msg/JointState")
            assert "MSG: std_msgs/Header" in gimbal["schema"] and "MSG: builtin_interfaces/Time" in gimbal["schema"]
            await c.send(op="subscribe", subscriptions=[{"id": 1, "channelId": gimbal["id"]},
                                                         {"id": 2, "channelId": config["id"]}])
            await c.pump(lambda: sum(1 for d in c.data if d[0] == 1) >= 20 and any(d[0] == 2 for d in c.data)
                         and c.times, 60, "20 gimbal messages, the configuration and the time")
            store = get_typestore(Stores.EMPTY)
            store.register(get_types_from_msg(gimbal["schema"], gimbal["schemaName"]))
            store.register(get_types_from_msg(config["schema"], config["schemaName"]))
            samples = [(t, store.deserialize_cdr(p, "sensor_msgs/msg/JointState")) for s, t, p in c.data if s == 1]
            for log_time, msg in samples:
                assert list(msg.name) == ["alpha1", "alpha2"] and len(msg.position) == 2
                assert log_time == msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec > 0
            stamps = [t for t, _ in samples]
            assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
            assert max(c.times) > 0

            def last_config():
                raw = [p for s, _, p in c.data if s == 2][-1]
                return yaml.safe_load(store.deserialize_cdr(raw, "std_msgs/msg/String").data)["gyro_sim"][
                    "ros__parameters"]

            assert last_config()["m21"] == 0.1
            await c.send(op="getParameters", parameterNames=[], id="all")
            await c.pump(lambda: any(p.get("id") == "all" for p in c.ops.get("parameterValues", [])), 30,
                         "the parameter values")
            values = {p["name"]: p["value"] for p in next(p for p in c.ops["parameterValues"]
                                                            if p.get("id") == "all")["parameters"]}
            assert values["/gyro_sim.m21"] == 0.1 and values["/gyro_sim.model"] == "esg"
            assert values["/gyro_sim.latitude_deg"] == 55.8

            await c.send(op="setParameters", parameters=[{"name": "/gyro_sim.m21", "value": 5.0}], id="bad")
            await c.pump(lambda: any(p.get("id") == "bad" for p in c.ops.get("parameterValues", [])), 30,
                         "the refused set's answer")
            answer = next(p for p in c.ops["parameterValues"] if p.get("id") == "bad")["parameters"]
            assert [(p["name"], p["value"]) for p in answer] == [("/gyro_sim.m21", 0.1)]  # unchanged
            await c.pump(lambda: c.ops.get("status"), 30, "the refusal's status message")
            reason = c.ops["status"][-1]["message"]
            # the reason the ROS parameter service gives (rclpy checks the descriptor's range first)
            assert reason == "Parameter m21 out of range Min: -1.0, Max: 1.0, value: 5.0", reason
            await c.send(op="setParameters", parameters=[{"name": "/gyro_sim.latitude_deg", "value": 10.0}],
                         id="ro")
            await c.pump(lambda: len(c.ops.get("status", [])) >= 2, 30, "the read-only refusal")
            # rclpy's own words for a read-only parameter, as the ROS parameter service gives them
            assert c.ops["status"][-1]["message"] == "Trying to set a read-only parameter: latitude_deg."

            await c.send(op="setParameters", parameters=[{"name": "/gyro_sim.m21", "value": 0.05}], id="good")
            await c.pump(lambda: any(p.get("id") == "good" for p in c.ops.get("parameterValues", [])), 30,
                         "the accepted set's answer")
            answer = next(p for p in c.ops["parameterValues"] if p.get("id") == "good")["parameters"]
            assert [(p["name"], p["value"]) for p in answer] == [("/gyro_sim.m21", 0.05)]
            await c.pump(lambda: last_config()["m21"] == 0.05, 30, "a /gyro/config with the new m21")

    asyncio.run(session())
    proc.send_signal(2)
    assert procs.wait(proc, 60) == 0, procs.log(proc)
