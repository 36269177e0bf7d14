"""Every place where gyro_sim relies on rclpy's or rmw's internals, in one module.

Each workaround checks what it relies on and raises :class:`InternalsError`,
naming the library and what changed, instead of degrading silently when a
new rclpy moves the internal.  ``test/test_internals.py`` exercises each one
against the installed libraries, so an upgrade that breaks one fails there.

* :func:`parameter_overrides`: what ``--ros-args`` and params files set for a
  node, before it declares anything (rclpy keeps it in
  ``Node._parameter_overrides``; there is no public accessor in Jazzy).
* :func:`take_message`: take one more message from a subscription's queue
  inside its callback (``Subscription.handle.take_message``, what the
  executor itself calls), so that one wait set serves a burst.
* :func:`serialize`: ``serialize_message`` cut to the CDR size: rmw_fastrtps
  returns its buffer size *estimate*, which can exceed what it serialized.
* :func:`reinstall_signal_handlers`: re-set, after rclpy's shutdown, the
  SIGINT/SIGTERM handlers Python records, so that the C-level handlers are
  ours for a run's last moments (a late signal once killed a finished run
  there; rclpy 7.1 alone does not reset them in a plain probe, so this is a
  guard, and test_internals checks the invariant it keeps).
* :func:`log_at`: log at a severity chosen at run time.  rclpy's logger
  remembers the severity of each call site (function, line, bytecode offset)
  and raises ``ValueError: Logger severity cannot be changed between calls``
  when the same call logs at another one, so ``getattr(logger, level)(text)``
  or ``(logger.error if x else logger.warning)(text)`` fails on its second
  severity: each severity needs its own call.
"""

from __future__ import annotations

import signal
from typing import Any, Dict

__all__ = ["InternalsError", "parameter_overrides", "take_message", "serialize", "reinstall_signal_handlers",
           "log_at", "LOG_LEVELS"]

#: the severities :func:`log_at` takes, as the names of rclpy's logger methods
LOG_LEVELS = ("debug", "info", "warning", "error")


class InternalsError(RuntimeError):
    """An rclpy/rmw internal that gyro_sim relies on is not what it was."""


def parameter_overrides(node: Any) -> Dict[str, Any]:
    """The node's start-up parameter overrides (name -> rclpy Parameter), as rclpy holds them.

    The dict is rclpy's own: a change to it changes what the node declares with.
    """
    overrides = getattr(node, "_parameter_overrides", None)
    if not isinstance(overrides, dict):
        raise InternalsError(
            "rclpy.node.Node._parameter_overrides is gone or no longer a dict (this rclpy is "
            f"{_rclpy_version()}): gyro_sim reads it to see which parameters --ros-args set")
    return overrides


def take_message(sub: Any) -> Any:
    """One more message of ``sub``'s queue as ``(msg, info)``, or None if the queue is empty."""
    handle = getattr(sub, "handle", None)
    take = getattr(handle, "take_message", None)
    if take is None:
        raise InternalsError(
            "rclpy Subscription.handle.take_message is gone (this rclpy is "
            f"{_rclpy_version()}): gyro_sim's draining subscriptions take queued messages with it")
    with handle:
        return take(sub.msg_type, sub.raw)


def serialize(msg: Any) -> bytes:
    """``msg`` as the CDR bytes a DDS subscription would take (see the module docstring)."""
    from rclpy.serialization import serialize_message

    from gyro_sim.ros.cdr import cdr_size

    data = serialize_message(msg)
    size = cdr_size(msg)
    if len(data) < size:
        raise InternalsError(
            f"serialize_message gave {len(data)} bytes for a {type(msg).__name__} of {size} CDR bytes: "
            "the rmw no longer pads its buffer the way gyro_sim's trimming expects")
    return data[:size]


def reinstall_signal_handlers() -> None:
    """Re-set the SIGINT/SIGTERM handlers Python records (after ``rclpy.try_shutdown()``)."""
    for signum in (signal.SIGINT, signal.SIGTERM):
        handler = signal.getsignal(signum)
        if handler is not None:
            signal.signal(signum, handler)


def log_at(logger: Any, level: str, text: str) -> None:
    """``logger.<level>(text)`` for a ``level`` of :data:`LOG_LEVELS`, each from a call of its own."""
    if level == "error":
        logger.error(text)
    elif level == "warning":
        logger.warning(text)
    elif level == "info":
        logger.info(text)
    elif level == "debug":
        logger.debug(text)
    else:
        raise ValueError(f"log level {level!r} is not one of {', '.join(LOG_LEVELS)}")


def _rclpy_version() -> str:
    try:
        from importlib.metadata import version

        return version("ros-jazzy-rclpy")
    except Exception:  # noqa: BLE001 - only for the message
        return "of unknown version"
