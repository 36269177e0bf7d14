"""The simulator's command line, read before ``rclpy.init`` so that a typo never starts DDS.

``gyro_sim [--scenario NAME] [--ros-args ...]``: the scenario is shorthand for
``--ros-args --params-file config/NAME.yaml`` (first, so that the user's own
``--ros-args`` override it), and every params file is checked for the
simulator's section (one line on stderr, exit 2).  The node
(:mod:`gyro_sim.ros.sim_node`) gets the rclpy arguments.
"""

from __future__ import annotations

from typing import List, Sequence

from .cli import ArgumentParser, check_params_files, fail, ros_args_split
from .errors import ParamsError
from .params import SIM_NODE, SIM_PARAMS
from .resources import scenario_file

__all__ = ["PROG", "EXIT_SHORT", "parse_args"]

PROG = "gyro_sim"
#: Exit status of a run after which an acknowledging subscriber had not processed every sample
#: it was sent (named in the log; :func:`gyro_sim.flow_control.shortfall.short_error`).
EXIT_SHORT = 3


def parse_args(argv: Sequence[str]) -> List[str]:
    """The rclpy arguments (``[PROG, "--ros-args", ...]`` or ``[PROG]``) for the command line ``argv``."""
    own, ros = ros_args_split(argv)
    parser = ArgumentParser(
        prog=PROG,
        description="Simulate a gyroscope on the rotating Earth and publish it on ROS 2 topics "
                    "(/clock, /gyro/gimbal, /gyro/spin_axis, /gyro/config).",
        epilog="Parameters: --ros-args --params-file config/NAME.yaml -p name:=value "
               "(see the README's parameter table).")
    parser.add_argument("--scenario", metavar="NAME", help="shorthand for --ros-args --params-file config/NAME.yaml")
    args = parser.parse_args(own)
    if args.scenario:
        try:
            path = scenario_file(args.scenario)
        except ParamsError as exc:
            fail(parser.prog, str(exc))
        # the scenario first, so that the user's own --ros-args override it
        ros = ["--ros-args", "--params-file", str(path), *ros[1:]]
    check_params_files(parser.prog, ros, SIM_NODE, SIM_PARAMS)
    return [parser.prog, *ros]
