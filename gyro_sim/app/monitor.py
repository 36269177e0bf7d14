"""``gyro_monitor``: the monitor node, or the same estimator over a recorded bag.

* ``gyro_monitor [--ros-args ...]`` runs node ``gyro_monitor`` (see :mod:`gyro_sim.ros.monitor_node`).
* ``gyro_monitor --params FILE [--topic NAME] [--joints A1,A2]`` runs it on a rig driver's
  JointState topic, configured by the instrument file, no ``/gyro/config``: the same
  as ``--ros-args -p instrument:=FILE -r gyro/gimbal:=NAME -p joints:=[A1, A2]``.
* ``gyro_monitor --bag DIR [--json]`` reads the bag with the project's reader
  (no DDS, no ``rclpy.init``: only rclpy's CDR deserialiser), configures the
  estimator from the bag's ``/gyro/config`` and feeds it every ``/gyro/gimbal``
  sample in recorded order -- the numbers a live monitor would have reported.
* A rig's data, configured by an instrument file (``--params FILE``) instead:
  ``gyro_monitor --csv FILE --params FILE [--columns ...] [--units rad|deg]``
  and ``gyro_monitor --bag DIR --params FILE [--topic NAME] [--joints A1,A2]``
  (any rosbag2 bag, MCAP or sqlite3: :mod:`gyro_sim.rigdata`,
  :mod:`gyro_sim.app.rig_analysis`).

Bad input (no such bag, a damaged one, a bag without configuration, a bad
``--set``) gives one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import yaml

from gyro_monitor.params import MONITOR_NODE, MONITOR_PARAMS, NODE_ONLY
from gyro_monitor.session import MonitorSession
from gyro_monitor.verdict import LEVEL_NAMES, format_value
from gyro_sim.cli import ArgumentParser, check_params_files, fail, json_safe, ros_args_split, run
from gyro_sim.errors import BagError, GyroSimError, ParamsError
from gyro_sim.model.stepper import sample_period_s
from gyro_sim.params import SIM_PARAMS, load_yaml
from gyro_sim.stamps import stamp_ns
from gyro_sim.topics import CONFIG, GIMBAL, full_name

__all__ = ["main", "analyse_bag", "format_summary", "parse_settings"]

PROG = "gyro_monitor"
_MONITOR = {s.name: s for s in MONITOR_PARAMS}
_SIM = {s.name: s for s in SIM_PARAMS}


def parse_settings(items: Sequence[str]) -> Tuple[Dict[str, Any], Dict[str, Any]]:
    """``NAME=VALUE`` pairs (YAML values) split into (monitor options, simulator overrides)."""
    options: Dict[str, Any] = {}
    sim: Dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name:
            raise ParamsError(f"--set expects NAME=VALUE, got {item!r}")
        try:
            value = load_yaml(text)
        except yaml.YAMLError:
            raise ParamsError(f"--set {name}: cannot read the value {text!r}") from None
        if name in NODE_ONLY:
            raise ParamsError(f"--set {name}: a node's parameter; offline, give "
                              f"{'--params FILE' if name == 'instrument' else '--joints A1,A2'}")
        if name in _MONITOR:
            reason = _MONITOR[name].check(value)
            target = options
        elif name in _SIM:
            reason = _SIM[name].check(value)
            target = sim
        else:
            raise ParamsError(f"--set: unknown parameter {name!r}")
        if reason:
            raise ParamsError(f"--set: {reason}")
        target[name] = value
    return options, sim


def analyse_bag(path: Path, options: Optional[Dict[str, Any]] = None, overrides: Optional[Dict[str, Any]] = None,
                salvage: bool = False, namespace: Optional[str] = None,
                observe: Optional[Callable[[int, Tuple[float, ...], Any], None]] = None,
                model: Optional[str] = None) -> Dict[str, Any]:
    """The monitor session's summary over a bag, plus ``samples_published``, ``samples_recorded``, ``bag``.

    The bag's ``/gyro/config`` and ``/gyro/gimbal`` messages go, in recorded
    order, into the same :class:`~gyro_monitor.session.MonitorSession` the
    live node runs: a second ``/gyro/config`` (torques changed mid-run)
    reaches the estimator where it was recorded.  ``observe(t_ns, positions,
    estimator)``, if given, is called after every sample the estimator took
    (``gyro_plot`` draws the run from it).

    ``samples_published`` is the simulator's index of the last recorded
    sample (sample ``i`` is stamped ``i * dt``): the number it had published
    by then, so ``samples_published - samples_recorded`` is what the
    recording lost.

    The instrument read is the bag's only one, whatever its namespace, or the one in
    ``namespace`` (:func:`gyro_sim.recording.instrument.instrument_namespace`).

    With ``model``, a bag whose configuration is of another model is refused at its first
    ``/gyro/config``, before any sample is analysed.
    """
    from rclpy.serialization import deserialize_message  # CDR only: no rclpy.init, no DDS
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from gyro_sim.recording.instrument import instrument_namespace
    from gyro_sim.recording.reader import open_bag

    session = MonitorSession(options or {}, overrides or {}, observe=observe, strict=True)
    recorded = 0
    last_ns: Optional[int] = None
    with open_bag(path, salvage=salvage) as bag:
        ns = instrument_namespace(bag.topics, namespace, str(path))
        gimbal, config = full_name(GIMBAL.name, ns), full_name(CONFIG.name, ns)
        if gimbal not in bag.topics:
            raise BagError(f"{path}: no {gimbal} messages in this bag")
        if config not in bag.topics:
            raise BagError(f"{path}: no {config} in this bag: the simulator's parameters are unknown")
        for m in bag.messages([gimbal, config]):
            if m.topic == config:
                session.on_config(deserialize_message(m.data, String).data)
                if model is not None and session.values is not None and session.values["model"] != model:
                    raise BagError(f"{path}: a bag of model {session.values['model']!r}, not of the {model}")
                continue
            msg = deserialize_message(m.data, JointState)
            recorded += 1
            t_ns = stamp_ns(msg.header.stamp)
            last_ns = t_ns if last_ns is None else max(last_ns, t_ns)
            session.on_sample(t_ns, msg.name, msg.position)
    if session.values is None:
        raise BagError(f"{path}: {config} has no readable configuration")
    session.finish()
    session.close()
    out = session.summary()
    dt_ns = sample_period_s(session.values) * 1e9
    if session.values.get("unknown_torques"):  # a rig's data, imported (gyro_import): what the rig knew
        from gyro_sim.rigdata import instrument_from_values

        from .rig_analysis import torque_keys

        out.update(torque_keys(instrument_from_values(session.values, str(path)), out.get("fitted_cycle")))
    out["samples_recorded"] = recorded
    out["samples_published"] = 0 if last_ns is None else int(round(last_ns / dt_ns))
    out["bag"] = str(path)
    if ns != "/":
        out["namespace"] = ns
    return out


def format_summary(summary: Dict[str, Any]) -> str:
    """The verdict as people read it: the state, the message, then the diagnostics key/values."""
    levels = LEVEL_NAMES
    lines = [f"bag:        {summary['bag']}",
             f"verdict:    {summary['verdict']} ({levels.get(summary.get('level'), '?')})",
             f"            {summary.get('message', '')}",
             f"samples:    {summary['samples_recorded']} recorded, {summary['samples_published']} published"
             if summary.get("samples_published") is not None else
             f"samples:    {summary['samples_recorded']} read, {summary['sampling']['samples_skipped']} without "
             f"both angles; median interval {summary['sampling']['median_interval_s']:.4g} s, "
             f"{summary['sampling']['gaps']} gap(s)"]
    for name, row in summary.get("torques", {}).items():
        if row["identifiable"] is None:
            state = "no fit"
        elif row["identifiable"]:
            state = f"{format_value(row['value'])} +- {format_value(row['sd'])} (sd)"
        else:
            state = f"not identifiable here, held at {row['held_at']:g}"
        lines.append(f"torque {name}: {row['source']} (start {row['start']:g}), {state}")
    width = max((len(k) for k in summary.get("values", {})), default=0)
    for key, value in summary.get("values", {}).items():
        lines.append(f"  {key:<{width}}  {format_value(value)}")
    return "\n".join(lines)


def _run_node(ros: List[str]) -> None:
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    from gyro_sim.cli import stop_signals
    from gyro_sim.ros.monitor_node import GyroMonitorNode
    from gyro_sim.ros.spinning import WindDown, spin_until_done, teardown

    check_params_files(PROG, ros, MONITOR_NODE, (*MONITOR_PARAMS, *SIM_PARAMS))
    # our own SIGINT/SIGTERM handling: rclpy's would invalidate the context mid-callback
    with stop_signals(restore=False) as stop:
        rclpy.init(args=[PROG, *ros], signal_handler_options=SignalHandlerOptions.NO)
        node = None
        try:
            try:
                node = GyroMonitorNode()
            except (rclpy.exceptions.ParameterException, GyroSimError) as exc:
                fail(PROG, str(exc))
            # a stop signal (perhaps the simulator's too, from the same Ctrl-C): the samples still on
            # their way are processed and acknowledged first (gyro_sim.ros.spinning)
            wind_down = WindDown(lambda: node.samples_received, lambda: node.count_publishers(node.gimbal_topic) > 0)
            spin_until_done([node], lambda: bool(stop) and wind_down.done(), stop)
        except ExternalShutdownException:
            pass
        finally:
            if node is not None and node.estimator is not None:
                v = node.estimator.verdict()
                print(f"{v.state}: {v.message}", flush=True)
            teardown([node])


def _live_ros_args(args: argparse.Namespace) -> List[str]:
    """``--params``, ``--topic`` and ``--joints`` of a live run as the node's ``--ros-args``."""
    if args.params is None:
        return []
    out = ["--ros-args", "-p", f"instrument:={json.dumps(str(args.params.resolve()))}"]
    if args.topic is not None:
        out += ["-r", f"{GIMBAL.name}:={args.topic}"]
    if args.joints is not None:
        out += ["-p", f"joints:=[{', '.join(json.dumps(j) for j in args.joints)}]"]
    return out


def _parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(
        prog=PROG,
        description="Check a gyroscope's motion against theory: the monitor node (subscribes /gyro/gimbal "
                    "and /gyro/config; publishes /gyro/cone_angle, /gyro/cone_angle_mean, /gyro/converged, "
                    "/diagnostics, /gyro/markers), with --params FILE --topic NAME the node on a rig driver's "
                    "JointState topic, or with --bag or --csv the same estimator over a recording, offline.",
        epilog="Node parameters: --ros-args -p tolerance_deg:=0.05 -p hold_revolutions:=3 ... "
               "Simulator parameters given to the node (e.g. -p m21:=0.1) override /gyro/config. "
               "Live on a rig's driver: gyro_monitor --params rig.yaml --topic /rig/joint_states --joints outer,inner "
               "(or --ros-args -p instrument:=rig.yaml -r gyro/gimbal:=/rig/joint_states -p joints:=[outer,inner]).")
    parser.add_argument("--bag", metavar="DIR", type=Path, help="analyse a recorded bag offline (no DDS)")
    parser.add_argument("--json", action="store_true",
                        help="with --bag: print the result as JSON (keys: docs/outputs.md)")
    parser.add_argument("--namespace", metavar="NS",
                        help="with --bag: the instrument in namespace NS (needed when the bag holds several)")
    parser.add_argument("--salvage", action="store_true", help="with --bag: read the intact part of a damaged bag")
    rig = parser.add_argument_group("a rig's own data (docs/rig-data.md)")
    rig.add_argument("--csv", metavar="FILE", type=Path, help="analyse a rig logger's CSV (needs --params)")
    rig.add_argument("--params", metavar="FILE", type=Path,
                     help="the instrument file (model, latitude_deg, base, earth_rate, the torques it knows): "
                          "with --csv or --bag, reads a rig's log or any rosbag2 bag's JointState topic; "
                          "without, runs the node on a rig driver's topic (no /gyro/config)")
    rig.add_argument("--columns", metavar="SPEC", help="with --csv: time=COL,alpha1=[-]COL,alpha2=[-]COL")
    rig.add_argument("--units", choices=("rad", "deg"), default=None, help="with --csv: angle units (default rad)")
    rig.add_argument("--topic", metavar="NAME",
                     help="with --params (and --bag, or live): the JointState topic, a full name; live, default "
                          "/gyro/gimbal")
    rig.add_argument("--joints", metavar="A1,A2",
                     help="with --params (and --bag, or live): the outer and inner ring joint names")
    parser.add_argument("--set", metavar="NAME=VALUE", action="append", default=[],
                        help="with --bag: a monitor parameter (tolerance_deg=0.1) or a simulator parameter "
                             "overriding the bag's configuration; repeatable")
    return parser


def _check_flags(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Refuse options given without what they go with (one line, exit 2)."""
    offline = args.bag is not None or args.csv is not None
    if args.bag is not None and args.csv is not None:
        parser.error("--bag and --csv: give one of them")
    for flag, given in (("--json", args.json), ("--salvage", args.salvage), ("--set", args.set)):
        if given and not offline:
            parser.error(f"{flag} needs --bag or --csv")
    if args.csv is not None and args.params is None:
        parser.error("--csv needs --params FILE (the instrument file)")
    for flag, given in (("--columns", args.columns), ("--units", args.units)):
        if given is not None and args.csv is None:
            parser.error(f"{flag} needs --csv")
    for flag, given in (("--topic", args.topic), ("--joints", args.joints)):
        if given is None:
            continue
        if args.csv is not None:
            parser.error(f"{flag} reads a JointState topic (with --bag, or live), not a --csv log")
        if args.params is None:
            parser.error(f"{flag} needs --params FILE (the instrument file)")
    if args.topic is not None and not args.topic.startswith("/"):
        parser.error(f"--topic {args.topic!r}: give a full name, like /rig/joint_states")
    if args.joints is not None:
        args.joints = [j.strip() for j in args.joints.split(",")]
        if len(args.joints) != 2 or not all(args.joints) or args.joints[0] == args.joints[1]:
            parser.error(f"--joints {','.join(args.joints)}: give two different names, the outer and the inner "
                         "ring's: A1,A2")
    if args.salvage and args.params is not None:
        parser.error("--salvage reads this project's own bags only, not with --params")
    if args.namespace is not None:
        if args.bag is None:
            parser.error("--namespace needs --bag")
        if args.params is not None:
            parser.error("--namespace chooses among this project's instruments in a bag, not with --params "
                         "(give the driver's --topic)")


def analyse_rig(args: argparse.Namespace, options: Dict[str, Any]) -> Dict[str, Any]:
    """A rig's CSV or any rosbag2 bag, configured by the instrument file (:mod:`.rig_analysis`)."""
    from gyro_sim.rigdata import load_instrument, read_csv_log, read_foreign_bag

    from .rig_analysis import analyse_series

    instrument = load_instrument(args.params)
    how = instrument.unwrapping()
    if args.csv is not None:
        series = read_csv_log(args.csv, args.columns, args.units or "rad", how)
    else:
        series = read_foreign_bag(args.bag, args.topic, args.joints, how)
    out = analyse_series(series, instrument, options)
    out["samples_recorded"] = len(series) + series.samples_skipped
    out["samples_published"] = None
    out["bag"] = str(args.bag if args.bag is not None else args.csv)
    return out


def main(argv: Optional[Sequence[str]] = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    own, ros = ros_args_split(argv)
    parser = _parser()
    args = parser.parse_args(own)
    _check_flags(parser, args)
    if args.bag is None and args.csv is None:
        _run_node(ros + _live_ros_args(args))
        return

    def body() -> int:
        options, overrides = parse_settings(args.set)
        if args.params is not None:
            if overrides:
                raise ParamsError("--set: with --params the instrument file gives the gyroscope's parameters; "
                                  f"--set takes monitor parameters only (got {', '.join(overrides)})")
            summary = analyse_rig(args, options)
        else:
            summary = analyse_bag(args.bag, options, overrides, salvage=args.salvage, namespace=args.namespace)
        if args.json:
            out = {k: v for k, v in summary.items() if k not in ("values", "level", "message")}
            print(json.dumps(json_safe(out), indent=2, allow_nan=False))
        else:
            print(format_summary(summary))
        return 0

    run(PROG, body)


if __name__ == "__main__":
    main()
