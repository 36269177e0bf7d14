"""``gyro_stack --namespace esg1 --foxglove``: the live view of a namespaced instrument; its
Parameters panel names and sets that instrument's simulator (``/esg1/gyro_sim.NAME``)."""

from __future__ import annotations

import asyncio
import re
import sys
import time

import pytest
import yaml

websockets = pytest.importorskip("websockets", reason="the test client needs the websockets package")

from test_live_view import SUBPROTOCOL, Client, _channels  # noqa: E402 - after the skip

pytestmark = pytest.mark.ros


def test_the_live_view_of_a_namespaced_stack_sets_that_instruments_simulator(procs, ros_env):
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    proc = procs.start([sys.executable, "-m", "gyro_sim.app.stack", "--scenario", "moscow_stable", "--no-bag",
                        "--namespace", "esg1", "--foxglove", "127.0.0.1:0", "--set", "real_time_factor=20000",
                        "--set", "hold_revolutions=1000000", "--revolutions", "50", "--quiet"], "stack", env=ros_env)
    deadline = time.monotonic() + 90
    url = None
    while url is None:
        assert proc.poll() is None, procs.log(proc)
        assert time.monotonic() < deadline, "no live-view address printed:\n" + procs.log(proc)
        m = re.search(r"Foxglove live view on (ws://127\.0\.0\.1:\d+)", procs.log(proc))
        url = m.group(1) if m else None
        time.sleep(0.1)

    async def session():
        async with websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None) as ws:
            c = Client(ws)
            await c.pump(lambda: "/esg1/gyro/gimbal" in _channels(c) and "/esg1/gyro/config" in _channels(c), 60,
                         "the namespaced advertisements")
            assert not [t for t in _channels(c) if t.startswith("/gyro/")], sorted(_channels(c))
            config = _channels(c)["/esg1/gyro/config"]
            store = get_typestore(Stores.EMPTY)
            store.register(get_types_from_msg(config["schema"], config["schemaName"]))
            await c.send(op="subscribe", subscriptions=[{"id": 2, "channelId": config["id"]}])

            def last_config():
                raw = [p for s, _, p in c.data if s == 2]
                return raw and yaml.safe_load(store.deserialize_cdr(raw[-1], "std_msgs/msg/String").data)[
                    "gyro_sim"]["ros__parameters"]

            await c.pump(lambda: last_config(), 30, "the latched configuration")
            await c.send(op="getParameters", parameterNames=["/esg1/gyro_sim.m21"], id="one")
            await c.pump(lambda: any(p.get("id") == "one" for p in c.ops.get("parameterValues", [])), 30,
                         "getParameters")
            got = next(p for p in c.ops["parameterValues"] if p.get("id") == "one")["parameters"]
            assert [(p["name"], p["value"]) for p in got] == [("/esg1/gyro_sim.m21", 0.1)]
            # the root namespace's name is not this instrument's
            await c.send(op="setParameters", parameters=[{"name": "/gyro_sim.m21", "value": 0.05}], id="other")
            await c.pump(lambda: "status" in c.ops, 30, "the refusal")
            assert c.ops["status"][-1]["message"] == "/gyro_sim.m21: no such parameter of gyro_sim"
            await c.send(op="setParameters", parameters=[{"name": "/esg1/gyro_sim.m21", "value": 0.05}], id="good")
            await c.pump(lambda: any(p.get("id") == "good" for p in c.ops.get("parameterValues", [])), 30,
                         "the accepted set's answer")
            answer = next(p for p in c.ops["parameterValues"] if p.get("id") == "good")["parameters"]
            assert [(p["name"], p["value"]) for p in answer] == [("/esg1/gyro_sim.m21", 0.05)]
            await c.pump(lambda: last_config()["m21"] == 0.05, 30, "an /esg1/gyro/config with the new m21")

    asyncio.run(session())
    proc.send_signal(2)
    assert procs.wait(proc, 60) == 0, procs.log(proc)
