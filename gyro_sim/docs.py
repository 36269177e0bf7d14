"""The README's parameter and topic tables, generated so that they cannot drift.

    python -m gyro_sim.docs --write README.md     # regenerate the tables in place
    python -m gyro_sim.docs --check README.md     # exit 1 if they differ (test_readme.py does this)

The parameter tables come from the tables the nodes declare from
(:data:`gyro_sim.params.SIM_PARAMS`, :data:`gyro_monitor.params.MONITOR_PARAMS`);
the topic table is checked against a live graph by ``test/test_readme.py``.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path
from typing import Iterable, List, Tuple

from .params import SIM_PARAMS, ParamSpec

__all__ = ["TOPICS", "param_table", "topic_table", "render", "BLOCKS"]

#: (topic, type, publisher, QoS, content)
TOPICS: Tuple[Tuple[str, str, str, str, str], ...] = (
    ("/clock", "rosgraph_msgs/msg/Clock", "gyro_sim", "reliable, volatile, depth 1000",
     "sim time; the only /clock publisher"),
    ("/gyro/gimbal", "sensor_msgs/msg/JointState", "gyro_sim", "reliable, volatile, depth 1000",
     "`alpha1, alpha2` (gyrocompass: `alpha, beta`): position rad, velocity rad/s"),
    ("/gyro/spin_axis", "geometry_msgs/msg/Vector3Stamped", "gyro_sim", "reliable, volatile, depth 1000",
     "unit spin axis; frame `earth` (gyroscope) or `enu` (gyrocompass)"),
    ("/gyro/config", "std_msgs/msg/String", "gyro_sim", "reliable, transient local",
     "YAML of the full parameter set, itself a ROS params file"),
    ("/gyro/ack", "std_msgs/msg/Header", "gyro_monitor, gyro_record", "reliable, volatile",
     "flow control: last sample fully handled (frame_id = node)"),
    ("/gyro/cone_angle", "std_msgs/msg/Float64", "gyro_monitor", "reliable, volatile, depth 1000",
     "instantaneous rho, rad (gyrocompass: distance to the attractor)"),
    ("/gyro/cone_angle_mean", "std_msgs/msg/Float64", "gyro_monitor", "reliable, volatile, depth 1000",
     "rho averaged over the last complete revolution, rad"),
    ("/gyro/converged", "std_msgs/msg/Bool", "gyro_monitor", "reliable, transient local", "the convergence flag"),
    ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "gyro_monitor, gyro_record", "reliable, depth 10",
     "verdict as level + message; key/values in degrees; recorder counts"),
    ("/gyro/markers", "visualization_msgs/msg/MarkerArray", "gyro_monitor", "reliable, depth 10",
     "spin axis, Earth axis, predicted cones (frame `earth`)"),
)


def _md_table(header: Iterable[str], rows: Iterable[Iterable[str]]) -> str:
    header = list(header)
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(str(c).replace("|", "\\|") for c in row) + " |")
    return "\n".join(lines)


def param_table(specs: Iterable[ParamSpec]) -> str:
    rows = []
    for s in specs:
        default = f"`{s.default}`" if not isinstance(s.default, str) else f"`{s.default}`"
        flags = "read-only" if s.read_only else "runtime"
        models = "/".join(s.models) if s.models else "all"
        rows.append((f"`{s.name}`", s.kind, default, s.range_text() or "—", flags, models, s.description))
    return _md_table(("name", "type", "default", "range", "set", "model", "meaning"), rows)


def topic_table() -> str:
    return _md_table(("topic", "type", "from", "QoS", "content"),
                     ((f"`{t}`", f"`{ty}`", f, q, c) for t, ty, f, q, c in TOPICS))


def _monitor_specs() -> Tuple[ParamSpec, ...]:
    from gyro_monitor.params import MONITOR_PARAMS

    return tuple(MONITOR_PARAMS)


BLOCKS = {
    "sim-params": lambda: param_table(SIM_PARAMS),
    "monitor-params": lambda: param_table(_monitor_specs()),
    "topics": topic_table,
}


def render(text: str) -> str:
    """``text`` with every ``<!-- NAME:begin -->...<!-- NAME:end -->`` block regenerated."""
    for name, make in BLOCKS.items():
        pattern = re.compile(rf"(<!-- {name}:begin -->\n)(?:.*?\n)?(<!-- {name}:end -->)", re.S)
        if not pattern.search(text):
            raise SystemExit(f"gyro_sim.docs: no <!-- {name}:begin --> ... <!-- {name}:end --> block in the file")
        text = pattern.sub(lambda m: m.group(1) + make() + "\n" + m.group(2), text)
    return text


def main(argv: List[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m gyro_sim.docs", description=__doc__.splitlines()[0])
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--write", type=Path, metavar="FILE")
    g.add_argument("--check", type=Path, metavar="FILE")
    args = p.parse_args(argv)
    path = args.write or args.check
    text = path.read_text(encoding="utf-8")
    new = render(text)
    if args.write:
        path.write_text(new, encoding="utf-8")
        return 0
    if new != text:
        print(f"{path}: the generated tables are out of date; run python -m gyro_sim.docs --write {path}",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
