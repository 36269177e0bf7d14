"""The layers, checked from the source's imports (an AST scan, no import is executed).

* **pure**: everything under ``gyro_sim/`` and ``gyro_monitor/`` outside
  ``gyro_sim/ros/`` and ``gyro_sim/app/`` (models, theory, estimators, the bag
  library, the parameter and topic tables).  It imports no rclpy, no rosidl and
  no message package, and nothing of the two layers above.
* **ros**: ``gyro_sim/ros/``, the thin adapters (nodes, flow control, in-process
  hand-over, spinning, rclpy internals).  It imports no front end.
* **app**: ``gyro_sim/app/``, the front ends.  They sit on top and may import
  anything.

And no import circle between modules, lazy imports included.
"""

from __future__ import annotations

import ast
from pathlib import Path
from typing import Dict, List, Set, Tuple

REPO = Path(__file__).resolve().parent.parent
PACKAGES = ("gyro_sim", "gyro_monitor")
#: top-level modules that are ROS itself
ROS_ROOTS = {"rclpy", "rosidl_runtime_py", "rosidl_parser", "rmw", "rcl_interfaces", "builtin_interfaces",
             "rosgraph_msgs", "ament_index_python", "launch", "launch_ros"}
#: ament_index_python only *finds* installed files (share/): the bag library reads .msg files through it
PURE_MAY_USE = {"ament_index_python"}
RANK = {"pure": 0, "ros": 1, "app": 2}


def _module_name(path: Path) -> str:
    rel = path.relative_to(REPO).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _layer(module: str) -> str:
    if module.startswith("gyro_sim.ros"):
        return "ros"
    if module.startswith("gyro_sim.app"):
        return "app"
    return "pure"


def _sources() -> Dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((REPO / pkg).rglob("*.py")):
            out[_module_name(path)] = path
    return out


def _imports(path: Path, module: str) -> List[Tuple[str, int]]:
    """Every module an import statement names (absolute), anywhere in the file, with its line."""
    tree = ast.parse(path.read_text(), str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            found.append((target, node.lineno))
            # ``from pkg import module`` names a module too
            for a in node.names:
                found.append((f"{target}.{a.name}", node.lineno))
    return found


def _is_ros(name: str) -> bool:
    root = name.split(".")[0]
    return root in ROS_ROOTS or root.endswith("_msgs") or root.endswith("_interfaces")


def test_there_are_modules_in_every_layer():
    layers = {_layer(m) for m in _sources()}
    assert layers == {"pure", "ros", "app"}


def test_pure_modules_import_no_ros_and_no_upper_layer():
    bad = []
    for module, path in _sources().items():
        if _layer(module) != "pure":
            continue
        for name, line in _imports(path, module):
            root = name.split(".")[0]
            if _is_ros(name) and root not in PURE_MAY_USE:
                bad.append(f"{path.relative_to(REPO)}:{line} imports {name}")
            elif root in PACKAGES and _layer(name) != "pure":
                bad.append(f"{path.relative_to(REPO)}:{line} imports {name} ({_layer(name)} layer)")
    assert not bad, "pure modules reaching up:\n" + "\n".join(bad)


def test_imports_point_down():
    bad = []
    for module, path in _sources().items():
        here = RANK[_layer(module)]
        for name, line in _imports(path, module):
            if name.split(".")[0] in PACKAGES and RANK[_layer(name)] > here:
                bad.append(f"{path.relative_to(REPO)}:{line} ({_layer(module)}) imports {name} ({_layer(name)})")
    assert not bad, "\n".join(bad)


def test_only_front_ends_import_both_packages_ros_and_app_layers():
    """A node module (ros layer) never imports a front end; front ends are where the two
    packages' upper layers meet (gyro_monitor's session under a ros node, for the CLIs)."""
    for module, path in _sources().items():
        if _layer(module) == "app":
            continue
        names = {n for n, _ in _imports(path, module)}
        assert not any(n.startswith("gyro_sim.app") for n in names), module


def test_no_import_circle():
    sources = _sources()
    graph: Dict[str, Set[str]] = {}
    for module, path in sources.items():
        deps = set()
        for name, _ in _imports(path, module):
            # the longest prefix that is one of our modules
            parts = name.split(".")
            for i in range(len(parts), 0, -1):
                candidate = ".".join(parts[:i])
                if candidate in sources and candidate != module:
                    deps.add(candidate)
                    break
        graph[module] = deps
    # a package's __init__ re-exporting its modules is not a circle through them
    for module in graph:
        graph[module] = {d for d in graph[module] if not module.startswith(d + ".")}
    state: Dict[str, int] = {}
    stack: List[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                cycle = stack[stack.index(d):] + [d]
                raise AssertionError("import circle: " + " -> ".join(cycle))
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_the_scan_sees_an_upward_import(tmp_path):
    """The scan itself: a pure module that imports rclpy lazily, inside a function, is caught."""
    src = tmp_path / "probe.py"
    src.write_text("def f():\n    from rclpy.node import Node\n    from . import sibling\n")
    names = [n for n, _ in _imports(src, "gyro_sim.model.probe")]
    assert "rclpy.node" in names and "gyro_sim.model.sibling" in names
    assert _is_ros("sensor_msgs.msg") and _is_ros("rclpy") and not _is_ros("numpy")
