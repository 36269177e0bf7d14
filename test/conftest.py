"""Test isolation for everything that talks DDS, and the tiers of the suite.

Each pytest process (each pytest-xdist worker too) claims a ROS domain of its
own (an flock on a file per domain id, so two copies of the suite on one
machine never share one), discovers on localhost only, and at the end removes
the shared-memory files (Fast DDS', multiprocessing's) that its own processes
held and that no live process holds (test/shm_ledger.py).  Matplotlib gets a
configuration directory of the session's own, its font cache built here,
before any test: no result depends on a cache that a first run builds (the
build runs ``fc-list``, a subprocess the quick tier's guard would refuse).
Where Python is told not to write bytecode, the session compiles the tree's
own modules once for its processes and removes that bytecode at the end
(:func:`_compile_the_tree`): only speed depends on it.

Parallel runs (pytest.ini runs pytest-xdist workers): tests that share
something costly -- a module- or session-scoped fixture (the colcon build, a
fresh clone), a module's ``lru_cache``, test/estimator_support.py's caches --
go to one worker together, so each shared thing is made once
(:func:`work_units`); every other test is scheduled on its own.

Tiers (pytest.ini): a test that starts DDS or any subprocess carries the
``ros`` marker, so ``pytest -m "not ros"`` is the quick tier.  Tests using
the fixtures that start DDS or processes (:data:`ROS_FIXTURES`) are marked
here; a test that starts either without the marker fails loudly (the guard
below), so a new test cannot slip into the quick tier by mistake.  The one
subprocess the quick tier allows is ruff, in tests marked ``lint``.
"""

from __future__ import annotations

import json
import os
import random
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Dict, Sequence, Set, Tuple

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import support  # noqa: E402
from shm_ledger import LEDGER  # noqa: E402 - made here, at the start: it knows what was there before

DOMAIN = support.claim_domain()
os.environ.update(support.ros_env(DOMAIN))
# BLAS on one thread in the suite's processes: the xdist workers (started after this runs) and every
# process they start.  The workers already share the machine's cores, and OpenBLAS's threads beside
# them only spin: bench_fit's refit took 0.30 CPU-s with them and 0.21 without, in the same wall time.
# A variable already set is kept.  (The fit's worker process runs on one thread anyway, gyro_monitor.background.)
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
_MPLCONFIGDIR = os.environ["MPLCONFIGDIR"] = tempfile.mkdtemp(prefix="gyro_test_mpl_")
import matplotlib.font_manager  # noqa: E402, F401 - builds the font cache now, outside any test's guard


def _compile_the_tree() -> Tuple[list, list]:
    """Byte-compile the tree's own modules once, for every process the session starts: the files and the
    ``__pycache__`` directories made.

    The tests run the packages from the source tree.  Where PYTHONDONTWRITEBYTECODE is set (as on the
    machines this suite runs on) Python never writes that tree's ``__pycache__``, so each of the
    session's 500-odd processes compiled every module it imported again: 0.04 to 0.07 CPU-s a process
    (``gyro_stack --help`` 0.356 -> 0.288), about 3% of a whole run's py-spy samples.  Only the
    controller compiles (xdist's workers and the processes they start find the files); what it wrote
    goes at the end (:func:`pytest_unconfigure`), so a tree that had no bytecode has none afterwards.
    A Python that writes bytecode itself, or a file already there, is left alone.
    """
    if not sys.dont_write_bytecode or os.environ.get("PYTEST_XDIST_WORKER"):
        return [], []
    import importlib.util
    import py_compile

    made, new_dirs = [], []
    sources = [p for pkg in ("gyro_sim", "gyro_monitor") for p in sorted((support.REPO / pkg).rglob("*.py"))]
    sources += [p for p in sorted(Path(__file__).parent.glob("*.py")) if not p.name.startswith(("test_", "conftest"))]
    for src in sources:
        pyc = Path(importlib.util.cache_from_source(str(src)))
        if pyc.exists():
            continue
        if not pyc.parent.exists():
            new_dirs.append(pyc.parent)
        try:
            py_compile.compile(str(src), cfile=str(pyc), doraise=True)
        except (OSError, py_compile.PyCompileError):
            continue  # a read-only tree, or a module that does not compile: the import will say so
        made.append(pyc)
    return made, new_dirs


_BYTECODE, _BYTECODE_DIRS = _compile_the_tree()

# The fixtures (below) that start DDS in this process or hand out processes and their environment.
ROS_FIXTURES = frozenset({"ros_env", "rclpy_node", "procs"})


#: where a test module's source says its tests share a cache: the shared thing, or None for the module's own
_CACHES = (("estimator_support", "test/estimator_support.py"), ("lru_cache", None), ("functools.cache", None))


def _shared_keys(item: pytest.Item) -> Set[str]:
    """What ``item`` shares with other tests: module-, package- or session-scoped fixtures of the suite's own
    (not pytest's or a plugin's), and the caches its module's source uses (:data:`_CACHES`)."""
    keys = set()
    info = getattr(item, "_fixtureinfo", None)
    for name in (info.names_closure if info else ()):
        defs = info.name2fixturedefs.get(name) or ()
        if defs and defs[-1].scope != "function" and defs[-1].baseid:
            keys.add(f"{defs[-1].baseid}::{name}")
    module = item.nodeid.split("::", 1)[0]
    try:
        source = Path(str(item.fspath)).read_text()
    except OSError:
        source = ""
    keys.update(shared or module for needle, shared in _CACHES if needle in source)
    return keys


def work_units(items: Sequence[pytest.Item]) -> Dict[str, str]:
    """``{nodeid: unit}``: tests joined, directly or through others, by what they share (:func:`_shared_keys`)
    make one unit; a test that shares nothing is a unit by itself (its nodeid)."""
    parent: Dict[str, str] = {}

    def root(x: str) -> str:
        while parent.setdefault(x, x) != x:
            x = parent[x]
        return x

    for item in items:
        for key in _shared_keys(item):
            parent[root(key)] = root(item.nodeid)
    return {item.nodeid: root(item.nodeid) for item in items}


_UNITS_KEY = "gyro_work_units"  # the file of work units, in each xdist worker's workerinput


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node):
    """The controller tells each worker where to write the work units it collected."""
    node.workerinput[_UNITS_KEY] = str(Path(tempfile.gettempdir()) / f"gyro_work_units_{os.getpid()}.json")


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_make_scheduler(config, log):
    """``--dist loadscope`` (pytest.ini) by the work units the workers collected (:func:`work_units`),
    the largest units first, so that whatever tests share is made on one worker, once."""
    if config.getvalue("dist") != "loadscope":
        return None
    from xdist.scheduler import LoadScopeScheduling

    path = Path(tempfile.gettempdir()) / f"gyro_work_units_{os.getpid()}.json"
    units: Dict[str, str] = {}

    class SharedStateScheduling(LoadScopeScheduling):
        def _split_scope(self, nodeid: str) -> str:
            if not units and path.is_file():  # written by the workers before they reported their collection
                units.update(json.loads(path.read_text()))
            return units.get(nodeid, nodeid)

    config.add_cleanup(lambda: path.unlink(missing_ok=True))
    return SharedStateScheduling(config, log)


def pytest_report_header(config):
    return f"ROS_DOMAIN_ID={DOMAIN} (claimed), discovery LOCALHOST, rmw {os.environ['RMW_IMPLEMENTATION']}"


def pytest_collection_modifyitems(config, items):
    """Mark ``ros`` every test that uses a fixture of :data:`ROS_FIXTURES` (directly or through another fixture);
    on an xdist worker, write the work units of the collection for the controller's scheduler."""
    for item in items:
        if ROS_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.ros)
    path = getattr(config, "workerinput", {}).get(_UNITS_KEY)
    if path:
        scratch = Path(f"{path}.{os.getpid()}")  # every worker writes the same: whole files, renamed
        scratch.write_text(json.dumps(work_units(items)))
        scratch.replace(path)


def pytest_sessionfinish(session, exitstatus):
    LEDGER.remove_stale()


def pytest_unconfigure(config):
    shutil.rmtree(_MPLCONFIGDIR, ignore_errors=True)
    for pyc in _BYTECODE:
        pyc.unlink(missing_ok=True)
    for directory in _BYTECODE_DIRS:
        try:
            directory.rmdir()  # only if nothing else was put there meanwhile
        except OSError:
            pass


class TierError(AssertionError):
    """A test outside the ``ros`` tier started DDS or a subprocess."""


def _is_ruff(args) -> bool:
    argv = [args] if isinstance(args, (str, bytes, os.PathLike)) else list(args)
    return bool(argv) and Path(os.fsdecode(argv[0])).name == "ruff"


class _TierGuard:
    """While installed, starting a process or initialising an rclpy context raises :class:`TierError`.

    Installed around the setup and the call of a test outside the ``ros`` tier, so that module- and
    session-scoped fixtures the test is the first to need are caught as well.
    """

    _OS_CALLS = ("system", "fork", "forkpty", "posix_spawn", "posix_spawnp")

    def __init__(self, item: pytest.Item):
        self.nodeid = item.nodeid
        self.allow_ruff = item.get_closest_marker("lint") is not None
        self.saved: list = []

    def refuse(self, what: str):
        raise TierError(f"{self.nodeid} {what} but is not marked 'ros': mark it @pytest.mark.ros (pytest.ini, "
                        f"test/conftest.py) so that `pytest -m \"not ros\"` stays free of DDS and subprocesses")

    def _patch(self, owner, name: str, replacement) -> None:
        self.saved.append((owner, name, getattr(owner, name)))
        setattr(owner, name, replacement)

    def install(self) -> None:
        guard = self
        execute_child = subprocess.Popen._execute_child

        def guarded_execute_child(popen, args, *rest, **kw):
            if not (guard.allow_ruff and _is_ruff(args)):
                guard.refuse(f"started a subprocess {args!r}")
            return execute_child(popen, args, *rest, **kw)

        self._patch(subprocess.Popen, "_execute_child", guarded_execute_child)
        for name in self._OS_CALLS:
            if hasattr(os, name):
                self._patch(os, name, lambda *a, _n=name, **k: guard.refuse(f"called os.{_n}"))
        try:
            from rclpy.context import Context
        except ImportError:  # no rclpy here: nothing to initialise
            return
        self._patch(Context, "init", lambda context, *a, **k: guard.refuse("initialised an rclpy context"))

    def uninstall(self) -> None:
        while self.saved:
            owner, name, original = self.saved.pop()
            setattr(owner, name, original)


def _guarded(item):
    """Run the wrapped phase of ``item`` under a :class:`_TierGuard` unless it is a ``ros`` test."""
    if item.get_closest_marker("ros") is not None:
        return (yield)
    guard = _TierGuard(item)
    guard.install()
    try:
        return (yield)
    finally:
        guard.uninstall()


# Setup (every fixture the test is the first to need, whatever its scope) and the call are
# guarded; teardown is not: after a test, pytest also finalizes the module- and session-scoped
# fixtures that *earlier* (ros) tests set up and no later test needs, and in a shuffled order that
# can fall on a quick test (a ros2 daemon stopped in its teardown was refused as if it were its own).
@pytest.hookimpl(wrapper=True)
def pytest_runtest_setup(item):
    return (yield from _guarded(item))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item):
    return (yield from _guarded(item))


@pytest.fixture
def rng(request) -> random.Random:
    """A random generator for a test's random moments, seeded from ``$GYRO_TEST_SEED`` if set, else afresh.

    The seed is in ``rng.seed_value`` (for the test's own messages) and in the report of a failure
    ("Captured seed"), with the environment setting that replays it.
    """
    seed = support.random_seed()
    request.node.add_report_section("setup", "seed", f"{support.SEED_ENV}={seed}  (set it to replay this test)")
    generator = random.Random(seed)
    generator.seed_value = seed  # type: ignore[attr-defined]
    return generator


@pytest.fixture
def ros_env():
    """Environment for subprocesses: this session's domain, localhost discovery."""
    return dict(os.environ)


@pytest.fixture
def procs(tmp_path):
    """Start processes that are stopped (SIGINT, then SIGKILL) when the test ends."""
    group = support.ProcessGroup(tmp_path)
    yield group
    group.stop_all()


@pytest.fixture
def rclpy_node():
    """An rclpy context and node in the test process, torn down afterwards."""
    import rclpy

    rclpy.init()
    node = rclpy.create_node(f"test_probe_{os.getpid()}")
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


@pytest.fixture(scope="session")
def colcon_install(tmp_path_factory):
    """One ``colcon build`` of the tracked files per session: ``(install dir, build result)``.

    Shared by test_colcon.py and test_ros2_tools.py (a build takes 10..30 s here)."""
    return support.colcon_build(tmp_path_factory.mktemp("colcon"))
