"""Two instruments side by side on one graph: two stacks, each in its own namespace.

    ros2 launch gyro_sim two_instruments.launch.py revolutions:=20 bag1:=runs/esg1 bag2:=runs/esg2

Each is :file:`gyro_stack.launch.py` in a namespace (``ns1``, ``ns2``: default
``esg1``, ``esg2``) with its own scenario or params file and bag; only the first
simulator publishes ``/clock`` (the second runs with ``publish_clock:=false``
and keeps its samples' own stamps).  The end of one simulator's run stops that
instrument's monitor and recorder only; the launch ends once both have.

Arguments: ``ns1``, ``ns2``, ``scenario1``, ``scenario2``, ``params_file1``,
``params_file2``, ``bag1``, ``bag2`` (empty: no recorder), ``revolutions``,
``real_time_factor``.
"""

from __future__ import annotations

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, GroupAction, IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration

from launch import LaunchDescription

PACKAGE = "gyro_sim"

ARGUMENTS = (
    ("ns1", "esg1", "the first instrument's namespace (it publishes /clock)"),
    ("ns2", "esg2", "the second instrument's namespace"),
    ("scenario1", "moscow_stable", "the first instrument's scenario"),
    ("scenario2", "moscow_stable", "the second instrument's scenario"),
    ("params_file1", "", "a params file for the first instead of its scenario"),
    ("params_file2", "", "a params file for the second instead of its scenario"),
    ("bag1", "", "the first instrument's bag directory (empty: no recorder)"),
    ("bag2", "", "the second instrument's bag directory (empty: no recorder)"),
    ("revolutions", "", "both: stop after this many revolutions (empty: the scenarios')"),
    ("real_time_factor", "", "both: sim seconds per wall second (empty: the scenarios')"),
)


def _instrument(i: int, publish_clock: str) -> GroupAction:
    stack = os.path.join(get_package_share_directory(PACKAGE), "launch", "gyro_stack.launch.py")
    args = {
        "namespace": LaunchConfiguration(f"ns{i}"),
        "scenario": LaunchConfiguration(f"scenario{i}"),
        "params_file": LaunchConfiguration(f"params_file{i}"),
        "bag": LaunchConfiguration(f"bag{i}"),
        "revolutions": LaunchConfiguration("revolutions"),
        "real_time_factor": LaunchConfiguration("real_time_factor"),
        "publish_clock": publish_clock,
        "end": "instrument",
    }
    # scoped: each stack's arguments are its own
    return GroupAction([IncludeLaunchDescription(PythonLaunchDescriptionSource(stack),
                                                 launch_arguments=args.items())])


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=text) for name, default, text in ARGUMENTS),
        _instrument(1, ""),
        _instrument(2, "false"),
    ])
