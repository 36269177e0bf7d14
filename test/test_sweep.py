"""``gyro_sweep`` end to end: real subprocesses, real Dask clusters on 127.0.0.1.

* a small (m21, m22) grid in ``theory`` mode: its rows equal ``gyro_predict --json``
  for the same points, and its map's seed (6.3) boundary separates the points
  with a first-order cycle from those without, as the theory says;
* a ``sim`` campaign's verdicts equal ``gyro_stack --json --no-bag`` for the same
  points (that side runs DDS);
* SIGKILL of gyro_sweep mid-campaign, a torn journal line, then a resume: every
  point exactly once, the ones done before not run again;
* a real ``dask scheduler`` and two ``dask worker`` processes, one SIGKILLed
  mid-run: the campaign completes with every point, a failing point (a bad
  parameter combination) is recorded with its error text;
* a malformed campaign is refused with one line, exit 2, before any work; so is one of more
  points than ``--max-points``, counted from the file without making a point or an array;
* the points made one at a time equal the campaign expanded whole (the old way, kept here as the
  reference), and gyro_sweep's results.parquet for small versions of the example campaigns equals
  the rows of those points run in this process in the same batches;
* the local cluster's dashboard, like its scheduler and workers, listens on 127.0.0.1 only.

Every test here but the quantile check, the point expansion and the counting starts subprocesses
(gyro_sweep, Dask's scheduler and workers), so they are in the ``ros`` tier; only the gyro_stack
comparison uses DDS.
"""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

import numpy as np
import pytest
import yaml
from shm_ledger import LEDGER
from support import NotedPopen, wait_until

from gyro_sim.app.sweep import DEFAULT_MAX_POINTS, _point_dict, default_batch
from gyro_sim.campaign.evaluate import flatten, run_points
from gyro_sim.campaign.spec import DEFAULT_MAX_REVOLUTIONS, load_campaign, parse_campaign, point_id
from gyro_sim.campaign.store import JOURNAL, ResultsDir, read_results, rows_to_table
from gyro_sim.errors import ParamsError
from gyro_sim.params import resolve
from gyro_sim.theory.first_order import existence_ratio

REPO = Path(__file__).resolve().parent.parent
DASK = Path(sys.executable).parent / "dask"
#: bounded waits (the shared 2-core machine is slow at times)
TIMEOUT_S = 600
PHI = 55.8


def sweep(camp: Path, out: Path, *args: str, timeout: float = TIMEOUT_S, env=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gyro_sim.app.sweep", str(camp), "-o", str(out), "--quiet",
                           "--json", *args], cwd=REPO, capture_output=True, text=True, timeout=timeout,
                          env=env)


def write_yaml(path: Path, doc: Dict[str, Any]) -> Path:
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def params_file(path: Path, values: Dict[str, Any], monitor: Optional[Dict[str, Any]] = None) -> Path:
    doc: Dict[str, Any] = {"gyro_sim": {"ros__parameters": values}}
    if monitor:
        doc["gyro_monitor"] = {"ros__parameters": monitor}
    return write_yaml(path, doc)


def rows(out: Path) -> List[Dict[str, Any]]:
    table, _meta = read_results(out)
    return table.to_pylist()


def same_rows(a: List[Dict[str, Any]], b: List[Dict[str, Any]]) -> bool:
    """Rows equal but for where and how long each point ran (NaN equal to NaN)."""
    def key(r: Dict[str, Any]) -> str:
        return json.dumps({k: v for k, v in r.items() if k not in ("wall_s", "worker")}, sort_keys=True)
    return [key(r) for r in a] == [key(r) for r in b]


def journal_lines(out: Path) -> int:
    path = out / JOURNAL
    return path.read_bytes().count(b"\n") if path.exists() else 0


# -- a grid in theory mode ------------------------------------------------------------
#: m22 on both sides of seed (6.3)'s boundary |m22| = ratio |m21| for both m21
#: (ratio 0.786 at 55.8 deg: 0.047 for m21 = 0.06, 0.079 for m21 = 0.1)
GRID_M21 = [0.06, 0.1]
GRID_M22 = [-0.1, -0.065, 0.065, 0.1]


@pytest.fixture(scope="module")
def grid_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("grid")
    camp = write_yaml(tmp / "grid.yaml", {"base": {"scenario": "moscow_stable"}, "mode": "theory",
                                          "axes": {"m21": {"list": GRID_M21}, "m22": {"list": GRID_M22}}})
    proc = sweep(camp, tmp / "out", "--workers", "2")
    assert proc.returncode == 0, proc.stderr
    return tmp, camp, tmp / "out", json.loads(proc.stdout)


@pytest.mark.ros
def test_grid_rows_equal_gyro_predict(grid_run):
    tmp, camp, out, summary = grid_run
    assert summary["points"] == summary["ok"] == len(GRID_M21) * len(GRID_M22) and summary["missing"] == 0
    table = rows(out)
    assert [r["index"] for r in table] == list(range(len(table)))
    # a stable and an unstable point against gyro_predict --json, column by column
    for r in (table[3], table[4]):
        pfile = params_file(tmp / f"point{r['index']}.yaml", {"model": "esg", "latitude_deg": PHI, "base": "polar",
                                                              "m21": r["params.m21"], "m22": r["params.m22"],
                                                              "rho0_deg": 60.0})
        proc = subprocess.run([sys.executable, "-m", "gyro_sim.app.predict", "--params", str(pfile), "--json"],
                              cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT_S)
        assert proc.returncode == 0, proc.stderr
        pred = json.loads(proc.stdout)
        params = pred.pop("params")
        assert pred.pop("model") == "esg"
        # as the table stores them (flatten: an empty list, such as unknown_torques', is JSON text)
        flat_params = flatten(params, "params")
        assert {k: r[k] for k in flat_params} == flat_params
        flat = flatten(pred, "theory")
        theory_cols = {k: v for k, v in r.items() if k.startswith("theory.")}
        # the same columns with the same values (a None mapping is one None column, as flatten makes it)
        assert theory_cols == flat
        assert json.loads(r["theory.exact.cycles"]) == pred["exact"]["cycles"]
    by_point = {(r["params.m21"], r["params.m22"]): r for r in table}
    stable = by_point[(0.1, 0.1)]
    assert stable["summary.stable_cycle"] and stable["status"] == "ok"
    assert stable["summary.rho_star_deg"] == pytest.approx(38.347, abs=1e-3)  # the README's table
    assert stable["summary.gap_deg"] == pytest.approx(38.347 - 38.181, abs=2e-3)


@pytest.mark.ros
def test_map_boundary_separates_the_points_as_the_theory_says(grid_run, tmp_path):
    from gyro_sim.app.plot import plot_sweep

    _tmp, _camp, out, _summary = grid_run
    fig = plot_sweep(out, tmp_path / "map.png")
    assert (tmp_path / "map.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    lines = [ln for ax in fig.axes for ln in ax.get_lines() if ln.get_gid() == "eq63_boundary"]
    assert len(lines) == 2 * 4  # both branches on each of the four maps
    ratio = existence_ratio(PHI)
    for ln in lines[:2]:
        x, y = ln.get_data()
        assert abs(y[-1] / x[-1]) == pytest.approx(ratio, rel=1e-12)
    table = rows(out)
    total_flips = 0
    for m21 in GRID_M21:
        # the drawn curve at this m21 (both branches), read back from the figure
        drawn = sorted(float(np.interp(m21, *ln.get_data())) for ln in lines[:2])
        column = sorted((r for r in table if r["params.m21"] == m21), key=lambda r: r["params.m22"])
        for r in column:
            inside = r["params.m22"] < drawn[0] or r["params.m22"] > drawn[1]
            # the seed's existence condition (6.3) and the full model agree on every point here
            assert r["summary.first_order_exists"] == inside, r
            assert r["summary.cycle_exists"] == inside, r
            assert r["summary.stable_cycle"] == (inside and r["params.m22"] > 0), r  # (6.4): stable iff m22 > 0 here
        # where existence flips between neighbours in m22, the drawn curve lies between them
        flips = [(a["params.m22"], b["params.m22"]) for a, b in zip(column, column[1:])
                 if a["summary.cycle_exists"] != b["summary.cycle_exists"]]
        for lo, hi in flips:
            assert any(lo < curve < hi for curve in drawn), (m21, lo, hi, drawn)
        total_flips += len(flips)
    assert total_flips == 2  # m21 = 0.1: the grid crosses both branches; m21 = 0.06: all four outside them


# -- sim mode against gyro_stack ------------------------------------------------------
def test_sim_verdicts_equal_gyro_stack(tmp_path, ros_env):
    base = {"model": "esg", "latitude_deg": PHI, "base": "polar", "m21": 0.1, "m22": 0.1, "rho0_deg": 45.0,
            "samples_per_revolution": 36, "revolutions": 40,
            # through the sensor, as gyro_stack publishes: encoder noise and a few dropped samples
            "noise_sigma_rad": [2e-5, 2e-5], "drop_probability": 0.01, "noise_seed": 7}
    # The fitted cycle refitted in line in both: gyro_stack's live monitor would refit it on a
    # background worker (fit_mode auto), whose warm starts depend on timing (measured: the fit's
    # sd of m11 15 % apart, its rho 3e-8 deg); gyro_sweep's headless runs always fit in line.
    monitor = {"fit_mode": "inline"}
    params_file(tmp_path / "base.yaml", base, monitor)
    camp = write_yaml(tmp_path / "sim.yaml", {"base": {"params": "base.yaml"}, "mode": "sim",
                                              "axes": {"m22": {"list": [0.1, -0.1]},
                                                       "rho0_deg": {"list": [45.0, 139.65]}}})
    proc = sweep(camp, tmp_path / "out", "--workers", "1")
    assert proc.returncode == 0, proc.stderr
    table = rows(tmp_path / "out")
    verdicts = []
    for r in table:
        point = params_file(tmp_path / f"p{r['index']}.yaml", dict(base, m22=r["params.m22"],
                                                                    rho0_deg=r["params.rho0_deg"]), monitor)
        stack = subprocess.run([sys.executable, "-m", "gyro_sim.app.stack", "--params", str(point), "--json",
                                "--no-bag", "--quiet"], cwd=REPO, env=ros_env, capture_output=True, text=True,
                               timeout=TIMEOUT_S)
        assert stack.returncode == 0, stack.stderr
        s = json.loads(stack.stdout)
        for key in ("verdict", "converged", "revolutions", "rho_mean_deg", "message", "level",
                    "samples_published", "samples_monitored", "simulator_error"):
            assert r[f"sim.{key}"] == s[key], key
        for key, value in flatten(s["values"], "sim.values").items():
            assert r[key] == value, key
        verdicts.append(s["verdict"])
    # m22 = 0.1: the stable cycle at 38.35 deg; m22 = -0.1: the unstable one at 141.65 deg (seed Fig. 1),
    # left towards the pole from 45 deg (the polar focus, until the revolution limit) and away from
    # it from 139.65 deg (DIVERGING, held for hold_revolutions): both ends of the stop rule ran
    assert verdicts[0] == "CONVERGED" and verdicts[2:] == ["POLAR_FOCUS", "DIVERGING"], verdicts
    assert table[0]["sim.revolutions_to_converge"] == table[0]["sim.revolutions"]
    assert table[2]["sim.revolutions_to_converge"] is None
    assert table[2]["sim.samples_published"] == 40 * 36 > table[3]["sim.samples_published"]  # limit vs settled
    assert all(r["sim.samples_monitored"] < r["sim.samples_published"] for r in table)  # the sensor dropped some


# -- resume after SIGKILL -------------------------------------------------------------
def compass_campaign(path: Path, mode: str, alphas: Sequence[float], periods: Sequence[float] = (0.0,)) -> Path:
    """Gyrocompass runs (seed 002) at the equator: cheap points; ``periods`` > 0 together with the
    base's k is a bad combination that the model refuses at run time."""
    return write_yaml(path, {"base": {"scenario": "gyrocompass_equator_17h"}, "mode": mode,
                             "set": {"samples_per_revolution": 48, "revolutions": 4},
                             "axes": {"alpha0_deg": {"list": list(alphas)},
                                      "period_north_s": {"list": list(periods)}}})


@pytest.mark.ros
def test_resume_after_sigkill_keeps_every_point_once(tmp_path):
    alphas = [float(a) for a in range(-170, 171, 20)]  # 18 points
    camp = compass_campaign(tmp_path / "c.yaml", "sim", alphas)
    n = load_campaign(camp).size
    out = tmp_path / "out"
    proc = NotedPopen([sys.executable, "-m", "gyro_sim.app.sweep", str(camp), "-o", str(out), "--quiet",
                             "--workers", "1"], cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        wait_until(None, lambda: journal_lines(out) >= 3 or proc.poll() is not None, TIMEOUT_S,
                   "three journaled points")
        assert proc.poll() is None, "the campaign ended before it could be killed: " + proc.stderr.read().decode()
        LEDGER.note(proc.pid)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        try:
            LEDGER.note(proc.pid)
            os.killpg(proc.pid, signal.SIGKILL)  # its cluster's worker processes (our own session)
        except ProcessLookupError:
            pass
        proc.stderr.close()
    before = journal_lines(out)
    assert 3 <= before < n
    with open(out / JOURNAL, "a") as fh:
        fh.write('{"id": "torn-by-a-kill", "sta')  # what a kill mid-write leaves
    res = sweep(camp, out, "--workers", "1")
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["done_before"] == before and summary["ran"] == n - before
    table = rows(out)
    ids = [r["id"] for r in table]
    assert len(ids) == len(set(ids)) == n
    assert sorted(r["params.alpha0_deg"] for r in table) == sorted(alphas)
    assert all(r["status"] == "ok" and r["sim.verdict"] for r in table)
    # the journal: every point once, the torn line gone
    lines = (out / JOURNAL).read_text().splitlines()
    assert len(lines) == n and len({json.loads(x)["id"] for x in lines}) == n
    # a third run has nothing to do
    again = sweep(camp, out, "--workers", "1")
    assert again.returncode == 0 and json.loads(again.stdout)["ran"] == 0
    # and the killed-and-resumed campaign's table is the one a run from start to end writes
    whole = sweep(camp, tmp_path / "whole", "--workers", "1")
    assert whole.returncode == 0, whole.stderr
    assert same_rows(rows(out), rows(tmp_path / "whole"))


# -- a real scheduler, a killed worker ------------------------------------------------------
@pytest.mark.ros
def test_real_scheduler_survives_a_killed_worker(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    sched_file = tmp_path / "scheduler.json"
    started: List[subprocess.Popen] = []

    def start(args: Sequence[str], name: str) -> subprocess.Popen:
        log = open(tmp_path / f"{name}.log", "w")
        p = NotedPopen([str(DASK), *args], cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT)
        log.close()
        started.append(p)
        return p

    try:
        start(["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
               "--scheduler-file", str(sched_file)], "scheduler")
        wait_until(None, lambda: sched_file.exists() and sched_file.stat().st_size > 0, 120, "the scheduler file")
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        workers = [start(["worker", address, "--host", "127.0.0.1", "--nthreads", "1", "--no-nanny",
                          "--no-dashboard", "--name", f"w{i}"], f"worker{i}") for i in range(2)]

        def worker_names() -> Dict[str, str]:
            from distributed import Client

            with Client(address, timeout=30) as c:
                return {info["name"]: addr for addr, info in c.scheduler_info()["workers"].items()}

        wait_until(None, lambda: len(worker_names()) == 2, 120, "two workers")
        victim_address = worker_names()["w0"]
        alphas = [float(a) for a in range(-170, 171, 20)]
        camp = compass_campaign(tmp_path / "c.yaml", "both", alphas, periods=[0.0, 61200.0])
        n = load_campaign(camp).size
        out = tmp_path / "out"
        proc = NotedPopen([sys.executable, "-m", "gyro_sim.app.sweep", str(camp), "-o", str(out), "--quiet",
                                 "--json", "--scheduler", address], cwd=REPO, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        started.append(proc)
        wait_until(None, lambda: journal_lines(out) >= 4 or proc.poll() is not None, TIMEOUT_S, "four journaled points")
        assert proc.poll() is None, "the campaign ended before a worker could be killed"
        victim = workers[0]
        victim.send_signal(signal.SIGKILL)
        victim.wait(timeout=30)
        killed_at = journal_lines(out)
        stdout, stderr = proc.communicate(timeout=TIMEOUT_S)
        assert proc.returncode == 0, stderr
        summary = json.loads(stdout)
        assert summary["points"] == n and summary["missing"] == 0 and summary["ran"] == n
        table = rows(out)
        assert len({r["id"] for r in table}) == len(table) == n
        assert killed_at < n, "the kill came after the last point"
        # the points after the kill ran on the surviving worker (one result fetched from the
        # victim just before it died may be journaled just after)
        late = [json.loads(x) for x in (out / JOURNAL).read_text().splitlines()[killed_at:]]
        assert late and sum(r["worker"] == victim_address for r in late) <= 1
        # the bad combination (k and period_north_s both set) is an error row with its text; the rest ran
        bad = [r for r in table if r["params.period_north_s"] > 0]
        good = [r for r in table if r["params.period_north_s"] == 0]
        assert len(bad) == len(good) == len(alphas)
        assert all(r["status"] == "error" and "set either k" in r["error"] and "not both" in r["error"] for r in bad)
        assert all(r["status"] == "ok" and r["sim.verdict"] and r["theory.equilibria"] for r in good)
        assert summary["error"] == len(bad)
    finally:
        for p in reversed(started):
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in reversed(started):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)


# -- refusals ---------------------------------------------------------------------------
@pytest.mark.ros
@pytest.mark.parametrize("doc,needle", [
    ({"mode": "theory", "axes": {"m21": {"linspace": [0, 1]}}}, "axes.m21.linspace must be [start, stop, n]"),
    ({"mode": "fast", "axes": {"m21": {"list": [0.1]}}}, "mode must be one of theory, sim, both"),
    ({"mode": "theory", "axes": {"m99": {"list": [0.1]}}}, "'m99' is not a simulator parameter"),
    ({"mode": "theory", "axes": {"m21": {"list": [0.1, 2.0]}}}, "m21 must be <= 1"),
    ({"mode": "theory", "axes": {"m21": {"uniform": [0.0, 0.1]}}}, "need monte_carlo.count"),
    ({"mode": "theory", "axes": {"m21": {"list": [0.1]}}, "extra": 1}, "unknown key 'extra'"),
])
def test_malformed_campaign_is_refused_with_one_line(tmp_path, doc, needle):
    camp = write_yaml(tmp_path / "bad.yaml", doc)
    out = tmp_path / "out"
    proc = sweep(camp, out, "--workers", "1", timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("gyro_sweep: error: ")
    assert needle in proc.stderr
    assert not out.exists()  # refused before any work


@pytest.mark.ros
@pytest.mark.parametrize("axes,args,needle", [
    # the typo: a billion points, refused at once at the default limit
    ({"m21": {"linspace": [0, 1, 1_000_000_000]}}, (),
     f"1,000,000,000 points, more than the limit of {DEFAULT_MAX_POINTS:,} (gyro_sweep --max-points N raises it)"),
    ({"m21": {"linspace": [0, 0.1, 4]}, "m22": {"list": [0.1, 0.2, 0.3]}}, ("--max-points", "11"),
     "12 points, more than the limit of 11"),
    ({"m21": {"list": [0.1]}}, ("--max-points", "0"), "--max-points must be a positive number, got 0"),
])
def test_campaign_above_the_point_limit_is_refused_with_its_count(tmp_path, axes, args, needle):
    camp = write_yaml(tmp_path / "big.yaml", {"base": {"scenario": "moscow_stable"}, "mode": "theory", "axes": axes})
    out = tmp_path / "out"
    t0 = time.monotonic()
    proc = sweep(camp, out, "--workers", "1", *args, timeout=120)
    wall = time.monotonic() - t0
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("gyro_sweep: error: ")
    assert needle in proc.stderr
    assert not out.exists()  # nothing written
    assert wall < 60  # an interpreter's start and the file's checks (a billion points made would take days)


@pytest.mark.parametrize("body", [
    {"axes": {"m21": {"linspace": [0, 1, 1_000_000_000]}}},
    {"axes": {"m21": {"linspace": [0, 0.1, 100_000]}, "m22": {"linspace": [0, 0.1, 100_000]}}},
    {"axes": {"m21": {"normal": [0.1, 0.01]}}, "monte_carlo": {"count": 10**9, "seed": 1}},
])
def test_the_count_is_made_without_making_points_or_arrays(body):
    """Refused from the axes alone: the Python heap's peak while the file is read and refused
    stays under 1 MB (a billion float64 would be 8 GB; one point's resolved dict is about 5 kB)."""
    text = yaml.safe_dump({"base": {"scenario": "moscow_stable"}, "mode": "theory", **body})
    parse_campaign(text.replace("1000000000", "3").replace("100000", "3"), "warm")  # imports, caches
    tracemalloc.start()
    try:
        with pytest.raises(ParamsError, match=r"points, more than the limit of 1,000,000 "):
            parse_campaign(text, "big", max_points=1_000_000)
        _now, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 1_000_000, peak


def eager_points(camp) -> List[tuple]:
    """The campaign expanded whole, as gyro_sweep did before it made points one at a time: the
    product of the grid axes' values (numpy.linspace, the list), then for each random axis in file
    order one default_rng(seed) array of shape (grid points, count)."""
    grid = camp.grid_axes
    values = []
    for a in grid:
        if a.kind == "linspace":
            start, stop = a.args
            values.append([a.convert(float(v)) for v in np.linspace(start, stop, a.n)])
        else:
            values.append(list(a.values))
    combos = list(itertools.product(*values)) if grid else [()]
    count = camp.count or 1
    draws = {}
    rng = np.random.default_rng(camp.seed)
    for a in camp.random_axes:
        lo, hi = a.args
        shape = (len(combos), count)
        draws[a.name] = rng.uniform(lo, hi, shape) if a.kind == "uniform" else rng.normal(lo, hi, shape)
    out = []
    for gi, combo in enumerate(combos):
        for j in range(count):
            axes = dict(zip((a.name for a in grid), combo))
            axes.update({name: float(arr[gi, j]) for name, arr in draws.items()})
            resolved = resolve({**camp.base_values, **camp.fixed, **axes})
            revs = int(camp.revolutions or resolved["revolutions"] or DEFAULT_MAX_REVOLUTIONS)
            out.append((point_id(resolved, camp.monitor, camp.mode, revs), len(out), axes, resolved, revs))
    return out


@pytest.mark.parametrize("doc", [
    {"mode": "theory", "axes": {"m21": {"linspace": [-0.1, 0.1, 11]}, "m22": {"linspace": [-0.1, 0.1, 11]}}},
    # across the draws' chunks (4096): 2 x 2,500 points of two random axes, a normal one first
    {"mode": "both", "set": {"samples_per_revolution": 60},
     "axes": {"m22": {"list": [0.1, 0.12]}, "m21": {"normal": [0.1, 0.01]}, "mc1": {"uniform": [-1e-3, 1e-3]}},
     "monte_carlo": {"count": 2500, "seed": 7}},
    # integral linspace values of an integer parameter, a one-value linspace, a list
    {"mode": "sim", "axes": {"samples_per_revolution": {"linspace": [30, 90, 3]}, "m21": {"linspace": [0.05, 0.05, 1]},
                             "m22": {"list": [0.1, -0.1]}}},
])
def test_points_made_one_at_a_time_equal_the_campaign_expanded_whole(doc):
    camp = parse_campaign(yaml.safe_dump({"base": {"scenario": "moscow_stable"}, **doc}), "camp")
    made = [(p.id, p.index, p.axes, p.values, p.revolutions) for p in camp.iter_points()]
    whole = eager_points(camp)
    assert len(made) == camp.size == len(whole)
    assert made == whole
    for i in (0, 1, camp.size // 2, camp.size - 1):
        p = camp.point(i)
        assert (p.id, p.index, p.axes, p.values, p.revolutions) == whole[i]


def example(name: str, tmp_path: Path, **changes: Any) -> Path:
    """An example campaign with some of its axes made smaller (run whole they take minutes here)."""
    doc = yaml.safe_load((REPO / "examples" / name).read_text())
    for key, value in changes.items():
        if key in doc["axes"]:
            doc["axes"][key] = value
        else:
            doc[key] = value
    return write_yaml(tmp_path / name, doc)


@pytest.mark.ros
@pytest.mark.parametrize("name,changes", [
    ("polar_m21_m22.yaml", {"m21": {"linspace": [-0.1, 0.1, 3]}, "m22": {"linspace": [-0.1, 0.1, 6]}}),
    ("polar_tolerance_mc.yaml", {"monte_carlo": {"count": 10, "seed": 1}}),
])
def test_streamed_results_equal_the_points_run_whole(tmp_path, name, changes):
    """gyro_sweep's results.parquet (points made and submitted as the run goes, a few batches in
    flight) against the campaign expanded whole and run in this process in the batches gyro_sweep
    used to make of its list: the same rows, columns and metadata, but for wall_s and worker."""
    camp_file = example(name, tmp_path, **changes)
    camp = load_campaign(camp_file)
    proc = sweep(camp_file, tmp_path / "out", "--workers", "2")
    assert proc.returncode == 0, proc.stderr
    points = [{"id": pid, "index": i, "axes": axes, "values": values, "revolutions": revs}
              for pid, i, axes, values, revs in eager_points(camp)]
    assert points == [_point_dict(p) for p in camp.iter_points()]
    size = default_batch(camp.mode, len(points), 2)
    expected = [r for i in range(0, len(points), size) for r in run_points(points[i:i + size], camp.mode, camp.monitor)]
    reference = rows_to_table(expected, camp.metadata())
    table, meta = read_results(tmp_path / "out")
    assert table.column_names == reference.column_names
    assert meta == json.loads(reference.schema.metadata[b"gyro_sweep"])
    assert same_rows(table.to_pylist(), reference.to_pylist())
    assert all(r["status"] == "ok" for r in expected)


def listening(pid: int) -> List[Any]:
    """The listening TCP sockets of a process and its children (psutil)."""
    import psutil

    parent = psutil.Process(pid)
    out = []
    for p in [parent, *parent.children(recursive=True)]:
        try:
            out += [c.laddr for c in p.net_connections(kind="inet") if c.status == psutil.CONN_LISTEN]
        except psutil.NoSuchProcess:
            pass
    return out


@pytest.mark.ros
def test_local_cluster_dashboard_listens_on_loopback_only(tmp_path):
    """The dashboard's address is printed at the start; it and every other socket the campaign's
    processes listen on (scheduler, workers, nannies) are on 127.0.0.1."""
    import urllib.request

    # 1,439 cheap points, about 50 s of work for the one worker, so that the cluster is still up when
    # the test asks its dashboard: 18 points were done 0.6 s after the dashboard's line (idle), and a
    # CI rehearsal's request was refused once.  The test kills the campaign when it is done.
    camp = compass_campaign(tmp_path / "c.yaml", "sim", [a / 4.0 for a in range(-719, 720)])
    err_path = tmp_path / "stderr.txt"
    with open(err_path, "w") as err:
        proc = NotedPopen([sys.executable, "-m", "gyro_sim.app.sweep", str(camp), "-o", str(tmp_path / "out"),
                                 "--workers", "1"], cwd=REPO, stdout=subprocess.DEVNULL, stderr=err,
                                start_new_session=True)
    try:
        wait_until(None, lambda: "dashboard" in err_path.read_text() or proc.poll() is not None, TIMEOUT_S,
                 "the dashboard line")
        assert proc.poll() is None, err_path.read_text()
        first = err_path.read_text().splitlines()[0]
        assert first.startswith("gyro_sweep: Dask dashboard at http://127.0.0.1:"), first
        port = int(first.split("http://127.0.0.1:")[1].split("/")[0])
        sockets = listening(proc.pid)
        assert any(a.port == port for a in sockets), (port, sockets)
        assert sockets and all(a.ip == "127.0.0.1" for a in sockets), sockets
        # it is the scheduler's HTTP server (its pages need bokeh; /health answers without)
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=30) as reply:
            assert reply.read() == b"ok"
        assert proc.poll() is None  # the campaign was running throughout
    finally:
        try:
            LEDGER.note(proc.pid)
            os.killpg(proc.pid, signal.SIGKILL)  # gyro_sweep and its cluster's processes (our own session)
        except ProcessLookupError:
            pass
        proc.wait(timeout=30)


@pytest.mark.ros
def test_another_campaign_in_the_same_directory_is_refused(grid_run, tmp_path):
    _tmp, _camp, out, _summary = grid_run
    other = write_yaml(tmp_path / "other.yaml", {"mode": "theory", "axes": {"m21": {"list": [0.1]}}})
    proc = sweep(other, out, "--workers", "1", timeout=120)
    assert proc.returncode == 2 and "holds another campaign" in proc.stderr


@pytest.mark.parametrize("n", [16, 200])
def test_quantile_intervals_of_the_monte_carlo_figure_cover_at_their_level(n):
    """The histogram's 95 % intervals for the 5/50/95 % quantiles, over 2,000 seeded samples of a
    normal population: each covers the true quantile at least 95 % of the time (and not absurdly
    more than the order statistics allow)."""
    from scipy.stats import norm

    from gyro_sim.app.plot import QUANTILES, quantile_interval

    seed = 20261216 + n
    rng = np.random.default_rng(seed)
    trials = 2000
    for q in QUANTILES:
        truth = norm.ppf(q)
        hits = 0
        for _ in range(trials):
            lo, hi = quantile_interval(rng.normal(size=n), q)
            hits += (lo is None or lo <= truth) and (hi is None or truth <= hi)
        rate = hits / trials
        # binomial standard error at 95 %: 0.5 %; allow 3 of them below the nominal level
        assert rate >= 0.95 - 3 * 0.0049, (q, n, rate, f"seed {seed}")
        assert rate <= 0.999 or n == 16, (q, n, rate, f"seed {seed}")


def _results_in_process(tmp_path: Path, doc: Dict[str, Any]) -> Path:
    """A theory campaign run in this process and stored through gyro_sweep's own store (its journal,
    then results.parquet with the metadata): the figures' input without a cluster."""
    text = yaml.safe_dump(doc)
    camp = parse_campaign(text, here=REPO / "examples")
    rows_ = run_points([_point_dict(p) for p in camp.iter_points()], camp.mode, camp.monitor)
    assert all(r["status"] == "ok" for r in rows_)
    store = ResultsDir(tmp_path / "results", text)
    try:
        store.append(rows_)
        store.compact(camp.metadata())
    finally:
        store.close()
    return store.path


def test_the_monte_carlo_figure_draws_each_quantile_with_its_interval(tmp_path):
    """The example's Monte Carlo campaign (8 draws): a histogram of the stable cycles' rho*, and for each
    quantile its line at the sample quantile and its band at quantile_interval's order statistics."""
    from gyro_sim.app.plot import QUANTILES, plot_sweep, quantile_interval

    doc = yaml.safe_load((REPO / "examples" / "polar_tolerance_mc.yaml").read_text())
    doc["monte_carlo"] = {"count": 8, "seed": 3}
    out = _results_in_process(tmp_path, doc)
    fig = plot_sweep(out, tmp_path / "mc.png")
    assert (tmp_path / "mc.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rho = np.array([r["summary.rho_star_deg"] for r in rows(out) if r["summary.rho_star_deg"] is not None])
    assert 4 <= len(rho) <= 8  # m21, m22 = 0.1 +- 0.01: most draws have a stable cycle (7 of these 8)
    (ax,) = fig.axes
    (histogram,) = ax.containers
    assert {bar.get_gid() for bar in histogram} == {"rho_histogram"}
    assert sum(bar.get_height() for bar in histogram) == len(rho)
    by_gid = {ln.get_gid(): ln for ln in ax.get_lines()}
    bands = {p.get_gid(): p for p in ax.patches if p.get_gid() and p.get_gid().endswith("_ci")}
    for q in QUANTILES:
        pct = int(round(q * 100))
        assert by_gid[f"quantile_{pct}"].get_xdata()[0] == pytest.approx(np.quantile(rho, q), rel=1e-12)
        lo, hi = quantile_interval(rho, q)
        band = bands[f"quantile_{pct}_ci"]  # axvspan's rectangle, its x in data units
        assert (band.get_x(), band.get_x() + band.get_width()) == pytest.approx(
            (rho.min() if lo is None else lo, rho.max() if hi is None else hi), rel=1e-12)
    assert f"{len(rho)} of 8 points with a stable cycle (seed 3)" in ax.get_title()


def test_a_campaign_of_one_grid_axis_is_drawn_as_rho_star_against_it(tmp_path):
    """One grid axis (m22 over 4 values, m21 fixed): the exact and first-order rho* as lines over m22,
    in the axis's order, equal to the table's columns (a point without a stable cycle left as a hole)."""
    from gyro_sim.app.plot import plot_sweep

    doc = {"base": {"scenario": "moscow_stable"}, "mode": "theory",
           "axes": {"m22": {"list": [0.12, 0.06, 0.1, 0.08]}}}
    out = _results_in_process(tmp_path, doc)
    fig = plot_sweep(out)
    (ax,) = fig.axes
    table = sorted(rows(out), key=lambda r: r["params.m22"])
    lines = {ln.get_gid(): ln for ln in ax.get_lines()}
    for gid, col in (("rho_star", "summary.rho_star_deg"),
                     ("rho_star_first_order", "summary.rho_star_first_order_deg")):
        x, y = lines[gid].get_data()
        assert list(x) == [r["params.m22"] for r in table]
        np.testing.assert_allclose(y, [np.nan if r[col] is None else r[col] for r in table], rtol=1e-12)
    assert any(r["summary.rho_star_deg"] is None for r in table)  # a point without a cycle: a hole in the line
    assert ax.get_xlabel() == "m22"
