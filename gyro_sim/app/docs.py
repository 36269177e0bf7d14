"""The README's parameter and topic tables, generated so that they cannot drift.

    python -m gyro_sim.app.docs --write README.md     # regenerate the tables in place
    python -m gyro_sim.app.docs --check README.md     # exit 1 if they differ (test_readme.py does this)

The parameter tables come from the tables the nodes declare from
(:data:`gyro_sim.params.SIM_PARAMS`, :data:`gyro_monitor.params.MONITOR_PARAMS`);
the topic table from :data:`gyro_sim.topics.TOPICS`, checked against a live graph by ``test/test_readme.py``.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path
from typing import Iterable, List, Tuple

from gyro_sim.params import SIM_PARAMS, ParamSpec
from gyro_sim.topics import TOPICS

__all__ = ["param_table", "topic_table", "render", "BLOCKS"]

def _md_table(header: Iterable[str], rows: Iterable[Iterable[str]]) -> str:
    header = list(header)
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(str(c).replace("|", "\\|") for c in row) + " |")
    return "\n".join(lines)


def param_table(specs: Iterable[ParamSpec]) -> str:
    rows = []
    for s in specs:
        # a bool as YAML and ROS write it (true, not Python's True)
        default = f"`{str(s.default).lower()}`" if isinstance(s.default, bool) else f"`{s.default}`"
        flags = "read-only" if s.read_only else "runtime"
        models = "/".join(s.models) if s.models else "all"
        rows.append((f"`{s.name}`", s.kind, default, s.range_text() or "—", flags, models, s.description))
    return _md_table(("name", "type", "default", "range", "set", "model", "meaning"), rows)


def topic_table() -> str:
    return _md_table(("topic", "type", "from", "QoS", "content"),
                     ((f"`{t.name}`", f"`{t.type}`", ", ".join(t.publishers), t.qos_text, t.description)
                      for t in TOPICS))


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
            raise SystemExit(f"gyro_sim.app.docs: no <!-- {name}:begin --> ... <!-- {name}:end --> block in the file")
        text = pattern.sub(lambda m: m.group(1) + make() + "\n" + m.group(2), text)
    return text


def main(argv: List[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m gyro_sim.app.docs", description=__doc__.splitlines()[0])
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
        print(f"{path}: the generated tables are out of date; run python -m gyro_sim.app.docs --write {path}",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
