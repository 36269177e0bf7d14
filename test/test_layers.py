"""The layers, checked from the source's imports (an AST scan, no import is executed).

The house, from the ground up (:data:`LAYERS`); a module may import its own
group and any layer below it, never one above, and no two groups of one layer
import each other:

0. **foundation**: ``gyro_sim.errors`` (the one exception root), ``gyro_sim.stamps``,
   ``gyro_sim.topics`` (the topic table), ``gyro_sim.resources`` (installed files),
   and the package faces;
1. **model**: ``gyro_sim.model``, the equations, the sensor and the integrator;
2. **params**: ``gyro_sim.params``, the parameter set a params file resolves to;
3. **theory**: ``gyro_sim.theory``, first-order and exact cycles, the gyrocompass equilibria;
4. **estimation**: ``gyro_monitor``, the monitor's estimators, fed plain numbers;
5. **recording**, **campaign**, **cli** and **rigdata**: the bag library, Dask campaigns, the
   argument parsing the nodes and front ends share, and the readers of a rig's own data;
6. **ros**: ``gyro_sim.ros``, the thin rclpy adapters;
7. **app**: ``gyro_sim.app``, the front ends.

Below ``ros`` nothing imports rclpy, rosidl or a message package.  And no import
circle between modules, lazy imports included.
"""

from __future__ import annotations

import ast
from pathlib import Path
from typing import Dict, List, Optional, Set, Tuple

REPO = Path(__file__).resolve().parent.parent
PACKAGES = ("gyro_sim", "gyro_monitor")
#: top-level modules that are ROS itself
ROS_ROOTS = {"rclpy", "rosidl_runtime_py", "rosidl_parser", "rmw", "rcl_interfaces", "builtin_interfaces",
             "rosgraph_msgs", "ament_index_python", "launch", "launch_ros"}
#: ament_index_python only *finds* installed files (share/): the bag library reads .msg files through it
PURE_MAY_USE = {"ament_index_python"}

#: the layers, lowest first: each a list of groups, each group the module prefixes it holds
LAYERS: List[Tuple[str, Dict[str, Tuple[str, ...]]]] = [
    ("foundation", {"foundation": ("gyro_sim.errors", "gyro_sim.stamps", "gyro_sim.topics",
                                   "gyro_sim.resources", "gyro_sim")}),
    ("model", {"model": ("gyro_sim.model",)}),
    ("params", {"params": ("gyro_sim.params",)}),
    ("theory", {"theory": ("gyro_sim.theory",)}),
    ("estimation", {"estimation": ("gyro_monitor",)}),
    ("recording and campaign", {"recording": ("gyro_sim.recording",), "campaign": ("gyro_sim.campaign",),
                                "cli": ("gyro_sim.cli", "gyro_sim.sim_cli"), "rigdata": ("gyro_sim.rigdata",),
                                "flow_control": ("gyro_sim.flow_control",)}),
    ("ros", {"ros": ("gyro_sim.ros",)}),
    ("app", {"app": ("gyro_sim.app",)}),
]
#: the first layer whose modules may talk ROS
ROS_FROM = "ros"


def _place(module: str) -> Optional[Tuple[int, str]]:
    """(rank of the layer, group) of ``module``: the group with the longest prefix that holds it."""
    best: Optional[Tuple[int, int, str]] = None
    for rank, (_layer_name, groups) in enumerate(LAYERS):
        for group, prefixes in groups.items():
            for prefix in prefixes:
                if module == prefix or (module.startswith(prefix + ".") and prefix != "gyro_sim"):
                    if best is None or len(prefix) > best[0]:
                        best = (len(prefix), rank, group)
    return None if best is None else (best[1], best[2])


def _rank(module: str) -> int:
    place = _place(module)
    assert place is not None, f"{module} is in no layer of LAYERS (test_layers.py): place it there"
    return place[0]


def _layer(module: str) -> str:
    return LAYERS[_rank(module)][0]


def _module_name(path: Path) -> str:
    rel = path.relative_to(REPO).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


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


def _own_module(name: str, sources: Dict[str, Path], exclude: str = "") -> Optional[str]:
    """The longest prefix of an imported ``name`` that is one of our modules (other than ``exclude``)."""
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        candidate = ".".join(parts[:i])
        if candidate in sources and candidate != exclude:
            return candidate
    return None


def _is_ros(name: str) -> bool:
    root = name.split(".")[0]
    return root in ROS_ROOTS or root.endswith("_msgs") or root.endswith("_interfaces")


def test_every_module_has_a_layer_and_every_layer_modules():
    sources = _sources()
    unplaced = [m for m in sources if _place(m) is None]
    assert not unplaced, "modules in no layer of LAYERS: " + ", ".join(unplaced)
    empty = [name for rank, (name, _) in enumerate(LAYERS) if not any(_rank(m) == rank for m in sources)]
    assert not empty, f"layers with no module: {empty}"


def test_the_layers_are_in_order():
    """The order the docs state (docs/architecture.md): model < theory < estimation < recording
    and campaign < ros < app, with the top-level modules placed in it."""
    order = [_rank(m) for m in ("gyro_sim.errors", "gyro_sim.stamps", "gyro_sim.topics", "gyro_sim.resources")]
    assert set(order) == {0}
    chain = ["gyro_sim.model.esg", "gyro_sim.params", "gyro_sim.theory.exact", "gyro_monitor",
             "gyro_sim.recording.writer", "gyro_sim.ros.sim_node", "gyro_sim.app.stack"]
    ranks = [_rank(m) for m in chain]
    assert ranks == sorted(ranks) and len(set(ranks)) == len(ranks), list(zip(chain, ranks))
    assert _rank("gyro_sim.campaign.spec") == _rank("gyro_sim.recording.writer") == _rank("gyro_sim.cli")


def test_no_module_imports_up_or_across():
    sources = _sources()
    bad = []
    for module, path in sources.items():
        rank, group = _place(module)
        for name, line in _imports(path, module):
            target = _own_module(name, sources, exclude=module)
            if target is None:
                continue
            t_rank, t_group = _place(target)
            if t_rank > rank or (t_rank == rank and t_group != group):
                bad.append(f"{path.relative_to(REPO)}:{line} ({LAYERS[rank][0]}/{group}) imports {target} "
                           f"({LAYERS[t_rank][0]}/{t_group})")
    assert not bad, "imports that point up or across a layer:\n" + "\n".join(bad)


def test_below_ros_nothing_imports_ros():
    ros_rank = [name for name, _ in LAYERS].index(ROS_FROM)
    bad = []
    for module, path in _sources().items():
        if _rank(module) >= ros_rank:
            continue
        for name, line in _imports(path, module):
            if _is_ros(name) and name.split(".")[0] not in PURE_MAY_USE:
                bad.append(f"{path.relative_to(REPO)}:{line} imports {name}")
    assert not bad, "modules below the ros layer importing ROS:\n" + "\n".join(bad)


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
        graph[module] = {t for t in (_own_module(n, sources, exclude=module) for n, _ in _imports(path, module))
                         if t is not None}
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


def test_the_order_refuses_up_and_across():
    """The placement itself: an estimator importing a node, or the bag library a campaign, is refused."""
    assert _rank("gyro_monitor.anything") < _rank("gyro_sim.ros.anything")
    assert _place("gyro_sim.recording.x")[0] == _place("gyro_sim.campaign.y")[0]
    assert _place("gyro_sim.recording.x")[1] != _place("gyro_sim.campaign.y")[1]
    assert _place("gyro_sim.errors") == (0, "foundation") and _place("gyro_sim.model") == (1, "model")
    assert _place("elsewhere") is None


def test_the_architecture_page_names_every_subpackage_and_layer():
    """docs/architecture.md names every subpackage (``model/``, ``cycle_fit/``, ...) and every layer of LAYERS."""
    page = (REPO / "docs" / "architecture.md").read_text(encoding="utf-8")
    packages = sorted({init.parent.relative_to(REPO).as_posix()
                       for pkg in PACKAGES for init in (REPO / pkg).rglob("__init__.py")})
    missing = [d for d in packages if f"{d.split('/')[-1]}/" not in page and f"`{d}`" not in page]
    assert not missing, f"docs/architecture.md does not name: {missing}"
    unnamed = [name for name, _ in LAYERS if name.split(" and ")[0] not in page]
    assert not unnamed, f"docs/architecture.md does not name the layers {unnamed}"


#: the longest a module may be (issue 18: a module a newcomer can read); data tables aside
MAX_MODULE_LINES = 600
#: modules that are data, not code
DATA_MODULES = {"gyro_sim/model/dop853_tableau.py"}


def test_no_module_is_longer_than_600_lines():
    long = {path.relative_to(REPO).as_posix(): n for pkg in PACKAGES for path in sorted((REPO / pkg).rglob("*.py"))
            if (n := len(path.read_text(encoding="utf-8").splitlines())) > MAX_MODULE_LINES
            and path.relative_to(REPO).as_posix() not in DATA_MODULES}
    assert not long, f"longer than {MAX_MODULE_LINES} lines: {long}"


def test_the_architecture_page_names_every_module_of_gyro_monitor():
    """Its module-by-module table of the estimation layer has a row (or a mention) for each module."""
    page = (REPO / "docs" / "architecture.md").read_text(encoding="utf-8")
    missing = [path.relative_to(REPO).as_posix() for path in sorted((REPO / "gyro_monitor").rglob("*.py"))
               if path.name != "__init__.py" and f"`{path.name}`" not in page]
    assert not missing, f"docs/architecture.md does not name: {missing}"
