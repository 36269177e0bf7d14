"""What every executable's front end shares: argument parsing, scenarios, errors.

What the README promises: ``--help`` works; a bad argument or parameter file gives one clear
line on stderr and exit status 2, never a traceback.  Parsing happens before
``rclpy.init`` so that a typo never starts DDS.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
import sys
from pathlib import Path
from typing import Any, Callable, Dict, Iterator, List, NoReturn, Optional, Sequence

from .errors import GyroSimError
from .params import SIM_NODE, USE_SIM_TIME, ParamSpec, load_params_file
from .resources import scenario_file

__all__ = ["json_safe", "check_params_files", "stop_signals", "ArgumentParser", "add_scenario_args", "scenario_values",
           "params_path", "run", "fail", "ros_args_split"]

EXIT_USAGE = 2


def fail(prog: str, message: str) -> NoReturn:
    """One line on stderr, exit status 2."""
    first = " ".join(str(message).split())
    print(f"{prog}: error: {first}", file=sys.stderr)
    raise SystemExit(EXIT_USAGE)


class ArgumentParser(argparse.ArgumentParser):
    """argparse with the README's error form: one line, exit 2 (not usage + message)."""

    def error(self, message: str) -> NoReturn:
        fail(self.prog, f"{message} (see {self.prog} --help)")


def add_scenario_args(parser: argparse.ArgumentParser, default: Optional[str] = None) -> None:
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--scenario", metavar="NAME", default=None,
                       help="a scenario file config/NAME.yaml" + (f" (default: {default})" if default else ""))
    group.add_argument("--params", metavar="FILE", type=Path, default=None,
                       help="a ROS 2 params file (the section gyro_sim: ros__parameters: ...)")
    parser.set_defaults(_default_scenario=default)


def params_path(args: argparse.Namespace) -> Optional[Path]:
    """The params file that ``--scenario`` or ``--params`` names (None: defaults only)."""
    if args.params is not None:
        return args.params
    name = args.scenario or getattr(args, "_default_scenario", None)
    return scenario_file(name) if name else None


def scenario_values(args: argparse.Namespace, node: str = SIM_NODE, **kwargs: Any) -> Dict[str, Any]:
    """Values the scenario or params file sets for ``node`` (checked)."""
    path = params_path(args)
    return load_params_file(path, node, **kwargs) if path else {}


def ros_args_split(argv: Sequence[str]) -> tuple[List[str], List[str]]:
    """Split ``argv`` into our own arguments and a ``--ros-args ...`` tail for rclpy."""
    argv = list(argv)
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        return argv[:i], argv[i:]
    return argv, []


def check_params_files(prog: str, ros_args: Sequence[str], node: str, specs: Sequence[ParamSpec] = ()) -> None:
    """Every ``--params-file`` in ``ros_args`` checked before rclpy reads it: one line, exit 2.

    rcl parses the whole file for every node, so the whole file must be
    sound; the section for ``node`` may set only ``specs`` (and use_sim_time).
    """
    for i, arg in enumerate(ros_args):
        if arg != "--params-file":
            continue
        if i + 1 >= len(ros_args):
            fail(prog, "--params-file needs a file name")
        try:
            load_params_file(ros_args[i + 1], node, (*specs, USE_SIM_TIME))
        except GyroSimError as exc:
            fail(prog, str(exc))


def run(prog: str, body: Callable[[], Optional[int]]) -> NoReturn:
    """Run a CLI body: user errors become one line and exit 2; Ctrl-C exits 130 quietly."""
    try:
        code = body()
    except GyroSimError as exc:
        fail(prog, str(exc))
    except KeyboardInterrupt:
        raise SystemExit(130) from None
    except BrokenPipeError:
        # the reader went away (| head): not an error of ours; keep Python from complaining at exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        raise SystemExit(0) from None
    raise SystemExit(0 if code is None else code)


@contextlib.contextmanager
def stop_signals(signums: Sequence[int] = (signal.SIGINT, signal.SIGTERM),
                 restore: bool = True) -> Iterator[List[int]]:
    """SIGINT and SIGTERM append to the yielded list instead of interrupting.

    For nodes that must finish cleanly whatever stops them (write the bag's
    summary, drain a replay): their loop checks the list.  Use with
    ``rclpy.init(signal_handler_options=SignalHandlerOptions.NO)``.  An
    executable that exits right after passes ``restore=False``: the signals
    are then ignored from the end of the block on, so that one arriving while
    it tears down cannot turn a clean run into a killed one (Python's own
    finalization would put the default handlers back for the last moments).
    """
    stop: List[int] = []

    def on_signal(signum: int, _frame: Any) -> None:
        stop.append(signum)

    old = {s: signal.signal(s, on_signal) for s in signums}
    try:
        yield stop
    finally:
        for s, h in old.items():
            signal.signal(s, h if restore else signal.SIG_IGN)


def json_safe(obj: Any) -> Any:
    """``obj`` ready for strict JSON (``allow_nan=False``): non-finite floats become null,
    mapping keys strings, tuples lists."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj
