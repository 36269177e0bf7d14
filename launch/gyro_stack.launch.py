"""The stack as three processes: simulator, monitor and (with ``bag``) recorder.

    ros2 launch gyro_sim gyro_stack.launch.py scenario:=moscow_stable revolutions:=30 bag:=runs/live
    ros2 launch gyro_sim gyro_stack.launch.py namespace:=esg2 publish_clock:=false ...

Arguments:
  scenario          a scenario of the package's config/ (default moscow_stable)
  params_file       a ROS params file instead of the scenario (its gyro_sim and gyro_monitor sections)
  bag               bag directory to record into (must not exist); empty: no recorder
  revolutions       overrides the scenario's (empty: the scenario's; 0: until stopped)
  real_time_factor  overrides the scenario's (empty: the scenario's; 0: as fast as the subscribers keep up)
  use_sim_time      for the monitor and the recorder (default true); the simulator is the /clock source
  namespace         the instrument's namespace (default: none): its three nodes and all its topics go there
                    (/esg2/gyro_sim, /esg2/gyro/gimbal, ...); /clock and /diagnostics stay global
  publish_clock     overrides the simulator's (empty: true): false leaves /clock to another instrument's simulator
  end               what the end of the simulator's run stops: ``launch`` (default: the whole launch) or
                    ``instrument`` (this instrument's monitor and recorder only: several instruments in one
                    launch, two_instruments.launch.py, which then ends once every process has)

The monitor and the recorder acknowledge on /gyro/ack, and the simulator waits
for both before its first sample (``wait_for_ackers``), so neither misses any
sample whichever process starts first.  When the simulator's run ends, the
launch shuts the others down with SIGINT: the recorder finishes its bag, the
monitor prints its verdict, and ``ros2 launch`` exits 0.  Ctrl-C does the same
at any time (the simulator stops publishing and lets the acknowledgers catch up).
"""

from __future__ import annotations

import os
from typing import List

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, EmitEvent, LogInfo, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown, matches_action
from launch.events.process import ShutdownProcess
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchContext, LaunchDescription

PACKAGE = "gyro_sim"

ARGUMENTS = (
    ("scenario", "moscow_stable", "scenario name: the package's config/NAME.yaml"),
    ("params_file", "", "a ROS params file to use instead of the scenario"),
    ("bag", "", "bag directory to record into (must not exist); empty: no recorder"),
    ("revolutions", "", "stop after this many revolutions (empty: the scenario's; 0: until stopped)"),
    ("real_time_factor", "", "sim seconds per wall second (empty: the scenario's; 0: as fast as acknowledged)"),
    ("use_sim_time", "true", "monitor and recorder on the simulator's /clock"),
    ("namespace", "", "the instrument's namespace (empty: the root one)"),
    ("publish_clock", "", "the simulator publishes /clock (empty: the simulator's default, true)"),
    ("end", "launch", "what the simulator's end stops: launch (all of it) or instrument (its own nodes)"),
)


def _nodes(context: LaunchContext) -> List:
    def arg(name: str) -> str:
        return LaunchConfiguration(name).perform(context).strip()

    params_file = arg("params_file")
    if not params_file:
        params_file = os.path.join(get_package_share_directory(PACKAGE), "config", arg("scenario") + ".yaml")
    bag = arg("bag")
    use_sim_time = ["-p", f"use_sim_time:={arg('use_sim_time')}"]
    sim_args = ["--params-file", params_file, "-p", f"wait_for_ackers:={2 if bag else 1}"]
    for name in ("revolutions", "real_time_factor", "publish_clock"):
        if arg(name):
            sim_args += ["-p", f"{name}:={arg(name)}"]

    end = arg("end")
    if end not in ("launch", "instrument"):
        raise ValueError(f"end:={end!r}: expected launch or instrument")
    # launch_ros puts each node, and so its relative topic names, in the namespace
    namespace = arg("namespace").strip("/") or None
    sim = Node(package=PACKAGE, executable="gyro_sim", output="screen", namespace=namespace, ros_arguments=sim_args)
    others = [Node(package=PACKAGE, executable="gyro_monitor", output="screen", namespace=namespace,
                   ros_arguments=["--params-file", params_file, *use_sim_time])]
    if bag:
        others.append(Node(package=PACKAGE, executable="gyro_record", output="screen", namespace=namespace,
                           arguments=["-o", bag], ros_arguments=use_sim_time))
    where = f" in /{namespace}" if namespace else ""

    def stop(reason: str, nodes: List) -> List:
        """The whole launch, or (end:=instrument) this instrument's ``nodes`` with SIGINT."""
        if end == "launch":
            return [EmitEvent(event=Shutdown(reason=reason))]
        return [EmitEvent(event=ShutdownProcess(process_matcher=matches_action(n))) for n in nodes]

    actions: List = [*others, sim, RegisterEventHandler(OnProcessExit(target_action=sim, on_exit=[
        LogInfo(msg=f"gyro_sim{where} has finished: stopping the monitor" + (" and the recorder" if bag else "")),
        *stop("the simulator's run ended", others),
    ]))]
    # A monitor or recorder that exits on its own (a bad argument, an existing bag
    # directory) would leave the simulator waiting for it: end the launch (or the instrument) instead.
    for node in others:
        actions.append(RegisterEventHandler(OnProcessExit(target_action=node, on_exit=stop(
            "a node of the stack exited", [sim, *(n for n in others if n is not node)]))))
    return actions


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=text) for name, default, text in ARGUMENTS),
        OpaqueFunction(function=_nodes),
    ])
