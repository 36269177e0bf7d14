"""A live Foxglove view of an in-process run, with no ROS install on the viewing side.

``gyro_stack --foxglove [HOST:]PORT`` serves the run over the Foxglove
WebSocket protocol with the ``foxglove-sdk`` package (subprotocol
``foxglove.sdk.v1``):

* every topic the stack's nodes publish is a channel with its ``ros2msg``
  schema (the full definition, dependencies appended, as in the bags:
  :func:`gyro_sim.recording.msgdefs.message_definition`) and ``cdr``
  encoding; the bytes are the ones the :class:`~gyro_sim.ros.local.LocalBus`
  serialized once for DDS, logged at the message's sim time;
* sim time is broadcast (the ``time`` capability), at most every
  :data:`TIME_PERIOD_S` of wall time;
* the simulator's parameters are the ``parameters`` capability, named
  ``/gyro_sim.NAME`` as foxglove_bridge names ROS parameters (the node's fully
  qualified name: ``/esg1/gyro_sim.NAME`` for an instrument in ``/esg1``).  A set request
  goes through the simulator node's own ROS parameter callbacks (the same
  validation, the same reasons): it is queued to the thread that spins the
  nodes, and a refusal comes back to the client as a status message with
  the reason, the value unchanged;
* a latched topic's last message is logged again when a client subscribes
  to it (the server only sends to clients already subscribed).

Binds to 127.0.0.1 unless told otherwise.
"""

from __future__ import annotations

import queue
import threading
import time
from concurrent.futures import Future
from typing import Any, Dict, List, Optional, Tuple

from gyro_sim import topics as table
from gyro_sim.errors import ParamsError
from gyro_sim.recording.msgdefs import has_leading_stamp, leading_stamp_ns, message_definition
from gyro_sim.ros.messages import type_name_of

__all__ = ["LiveView", "parse_address", "DEFAULT_HOST", "PARAM_PREFIX", "TIME_PERIOD_S"]

DEFAULT_HOST = "127.0.0.1"
#: foxglove_bridge's naming of a ROS parameter: ``/node.name``
PARAM_PREFIX = "/gyro_sim."
#: sim time goes out at most this often, wall s
TIME_PERIOD_S = 0.05
#: how long a client's set request waits for the spinning thread, s
SET_TIMEOUT_S = 5.0


def parse_address(text: str) -> Tuple[str, int]:
    """``PORT``, ``HOST:PORT`` or ``[IPv6]:PORT`` -> (host, port); ParamsError names a bad one."""
    host, port_text = DEFAULT_HOST, text
    if text.startswith("["):
        end = text.find("]")
        if end < 0 or text[end + 1:end + 2] != ":":
            raise ParamsError(f"--foxglove: expected [HOST]:PORT, got {text!r}")
        host, port_text = text[1:end], text[end + 2:]
    elif ":" in text:
        host, _, port_text = text.rpartition(":")
    try:
        port = int(port_text)
    except ValueError:
        raise ParamsError(f"--foxglove: the port must be a number, got {port_text!r}") from None
    if not 0 <= port <= 65535 or not host:
        raise ParamsError(f"--foxglove: expected [HOST:]PORT with a port in 0..65535, got {text!r}")
    return host, port


class LiveView:
    """The Foxglove server of one ``gyro_stack`` run (see the module docstring)."""

    def __init__(self, bus: Any, sim_node: Any, host: str = DEFAULT_HOST, port: int = 8765):
        import foxglove
        from foxglove import Capability
        from foxglove.websocket import ServerListener

        self._fg = foxglove
        self._bus = bus
        self._sim = sim_node
        #: the Foxglove name of simulator parameter NAME is this + NAME (PARAM_PREFIX in the root namespace)
        self.param_prefix = sim_node.get_fully_qualified_name() + "."
        #: what the instrument's topics resolve under (its relative names are the table's)
        self._own = table.full_name(table.GYRO_PREFIX, sim_node.get_namespace())
        self._channels: Dict[str, Any] = {}
        self._latched: Dict[str, bytes] = {}
        self._stamped: Dict[str, bool] = {}
        self._requests: "queue.Queue[Tuple[List[Any], Future]]" = queue.Queue()
        self._last_time = 0.0
        self._lock = threading.Lock()
        self.context = foxglove.Context()
        view = self

        class Listener(ServerListener):  # the server's thread calls these
            def on_get_parameters(self, client, param_names, request_id=None):
                return view._get_parameters(param_names)

            def on_set_parameters(self, client, parameters, request_id=None):
                return view._set_parameters(parameters)

            def on_subscribe(self, client, channel):
                view._resend_latched(channel.topic)

        try:
            self.server = foxglove.start_server(
                name="gyro_stack", host=host, port=port, context=self.context,
                capabilities=[Capability.Time, Capability.Parameters], supported_encodings=["cdr"],
                server_listener=Listener())
        except Exception as exc:  # noqa: BLE001 - the SDK raises its own error types
            raise ParamsError(f"--foxglove {host}:{port}: cannot serve there: {exc}") from None
        self.host, self.port = host, self.server.port
        bus.subscribe_serialized(self._on_message)

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def app_url(self) -> Optional[str]:
        return self.server.app_url()

    # -- data -----------------------------------------------------------------
    def _channel(self, topic: str) -> Any:
        ch = self._channels.get(topic)
        if ch is None:
            type_name = type_name_of(self._bus.msg_type(topic))
            schema = self._fg.Schema(name=type_name, encoding="ros2msg",
                                     data=message_definition(type_name).encode())
            ch = self._fg.Channel(topic, schema=schema, message_encoding="cdr", context=self.context)
            self._channels[topic] = ch
        return ch

    def _on_message(self, topic: str, data: bytes) -> None:
        """Every message the bus's publishers send, as its CDR bytes (the spinning thread)."""
        ch = self._channel(topic)
        meta = table.BY_NAME.get(table.GYRO_PREFIX + topic[len(self._own):] if topic.startswith(self._own)
                                  else topic)
        stamp = self._stamp(topic, data)
        if meta is not None and meta.qos == "latched":
            with self._lock:
                self._latched[topic] = data
        ch.log(data, log_time=stamp) if stamp else ch.log(data)
        if topic == table.CLOCK.name and stamp:
            now = time.monotonic()
            if now - self._last_time >= TIME_PERIOD_S:
                self._last_time = now
                self.server.broadcast_time(stamp)

    def _stamp(self, topic: str, data: bytes) -> Optional[int]:
        stamped = self._stamped.get(topic)
        if stamped is None:
            stamped = self._stamped[topic] = has_leading_stamp(type_name_of(self._bus.msg_type(topic)))
        return leading_stamp_ns(data) if stamped else None

    def _resend_latched(self, topic: str) -> None:
        with self._lock:
            data = self._latched.get(topic)
        if data is not None:
            self._channels[topic].log(data)

    def flush_time(self) -> None:
        """The last sample's time, whatever the throttle held back (at the end of a run)."""
        stamp = getattr(self._sim, "published", 0)
        if stamp:
            self.server.broadcast_time(int(self._sim.dt_s * 1e9 * stamp))

    # -- parameters -----------------------------------------------------------
    def _names(self) -> List[str]:
        return list(self._sim.values)

    def _foxglove_parameters(self, names: List[str]) -> List[Any]:
        out = []
        for name in names:
            value = self._sim.values[name]
            out.append(self._fg.Parameter(self.param_prefix + name, value=list(value) if isinstance(value, tuple)
                                          else value))
        return out

    def _get_parameters(self, param_names: List[str]) -> List[Any]:
        prefix = self.param_prefix
        wanted = [n[len(prefix):] for n in param_names if n.startswith(prefix)] if param_names \
            else self._names()
        return self._foxglove_parameters([n for n in wanted if n in self._sim.values])

    def _set_parameters(self, parameters: List[Any]) -> List[Any]:
        """Queue the request for the spinning thread and wait for its answer."""
        requests = []
        for p in parameters:
            prefix = self.param_prefix
            if not p.name.startswith(prefix) or p.name[len(prefix):] not in self._sim.values:
                self._status(f"{p.name}: no such parameter of {self._sim.get_name()}", error=True)
                continue
            requests.append((p.name[len(prefix):], p.get_value()))
        if requests:
            done: Future = Future()
            self._requests.put((requests, done))
            try:
                reasons = done.result(timeout=SET_TIMEOUT_S)
            except Exception as exc:  # noqa: BLE001 - a timeout: the run is over or stuck
                reasons = [f"not applied: {exc or 'the simulator did not answer'}"]
            for reason in reasons:
                self._status(reason, error=True)
        return self._foxglove_parameters([name for name, _ in requests] or [])

    def apply_pending(self) -> None:
        """Apply queued set requests through the simulator's ROS parameter callbacks
        (call it from the thread that spins the nodes)."""
        from rclpy.parameter import Parameter

        while True:
            try:
                requests, done = self._requests.get_nowait()
            except queue.Empty:
                return
            reasons = []
            for name, value in requests:
                if isinstance(value, list):
                    value = [float(v) for v in value]
                try:
                    result = self._sim.set_parameters([Parameter(name, value=value)])[0]
                except Exception as exc:  # noqa: BLE001 - rclpy refuses some values before the callbacks
                    reasons.append(f"{name}: {exc}")
                    continue
                if not result.successful:
                    reasons.append(result.reason)
            done.set_result(reasons)
            changed = [name for name, _ in requests]
            self.server.publish_parameter_values(self._foxglove_parameters(changed))

    def _status(self, message: str, error: bool) -> None:
        level = self._fg.StatusLevel.Error if error else self._fg.StatusLevel.Info
        self.server.publish_status(message, level)

    def stop(self) -> None:
        # answer whoever still waits: the run is over
        while True:
            try:
                _requests, done = self._requests.get_nowait()
            except queue.Empty:
                break
            done.set_result(["not applied: the run has ended"])
        self.server.stop()
