#!/usr/bin/env python3
"""gyro_sweep's throughput: points per second for theory and sim, 1 and 2 Dask workers.

    .venv/bin/python bench/bench_sweep.py [--theory N] [--sim N] [--memory-points N] [--json]

* ``bare``: the points through :func:`gyro_sim.campaign.evaluate.run_points` in
  this process, batch after batch (the batches of the 1-worker run): no Dask.
* ``dask, 1 worker`` / ``2 workers``: the same points as gyro_sweep submits them
  (``gyro_sim.app.sweep._task``, its default batch size) to a LocalCluster of
  single-threaded worker processes, timed from the first submission to the last
  result (cluster start-up reported apart).  Scaling efficiency = rate(2) / (2 rate(1)).
* Dask's overhead per point: (1-worker wall - bare wall) / points; and the cost of
  a task that does nothing, from 500 of them on one worker.
* The exact-cycle search per point: ``exact.cycles`` one set at a time (a batch
  of one, the cache cleared) against ``exact.cycles_batch`` over batches of 64,
  the same sets, in the same run.
* The map: ``gyro_sweep`` itself (a subprocess, local cluster of 2 workers) on
  the issue's ``theory`` map, ``--map-points`` (m21, m22) points on the polar base
  at 55.8 deg (m21, m22 from 0.02 to 0.2: cycles, none, and the map's edge),
  wall time from the command's start to its end, and its peak memory, read from
  ``getrusage``'s ``RUSAGE_CHILDREN`` (the largest process among gyro_sweep and
  its workers).

Theory points: polar base, latitude 55.8 deg, m21 and m22 on a grid around 0.1
(256 by default: a task batches up to 64 of them).
Sim points: the same base at 36 samples per revolution, at most 30 revolutions,
rho0 = 45 deg: each runs until the verdict settles (CONVERGED after ~20 revolutions).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Dict, List

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
# One BLAS thread, as in Dask's workers (their nanny sets these to 1): the bare loop must not
# get both cores from a threaded matrix product where a worker gets one.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import yaml  # noqa: E402

from gyro_sim.app.sweep import _client, _point_dict, _task, default_batch  # noqa: E402
from gyro_sim.campaign.evaluate import run_points  # noqa: E402
from gyro_sim.campaign.spec import parse_campaign  # noqa: E402


def _noop(x: int) -> int:
    return x


def campaign(mode: str, n: int) -> Any:
    side = max(1, int(round(n ** 0.5)))
    other = max(1, n // side)
    doc: Dict[str, Any] = {"base": {"scenario": "moscow_stable"}, "mode": mode,
                           "axes": {"m21": {"linspace": [0.08, 0.12, side]}, "m22": {"linspace": [0.08, 0.12, other]}}}
    if mode == "sim":
        doc["set"] = {"samples_per_revolution": 36, "rho0_deg": 45.0}
        doc["revolutions"] = 30
    return parse_campaign(yaml.safe_dump(doc), f"bench {mode}", REPO)


def point_dicts(camp: Any) -> List[Dict[str, Any]]:
    return [_point_dict(p) for p in camp.iter_points()]


def bare(camp: Any, points: List[Dict[str, Any]]) -> float:
    """The points in this process, in the batches a 1-worker cluster's tasks get (a theory batch
    searches its exact cycles together, so the batch size matters apart from Dask)."""
    size = default_batch(camp.mode, len(points), 1)
    t0 = time.perf_counter()
    rows = [r for i in range(0, len(points), size) for r in run_points(points[i:i + size], camp.mode, camp.monitor)]
    wall = time.perf_counter() - t0
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows if r["error"]]
    return wall


def on_dask(camp: Any, workers: int) -> Dict[str, float]:
    from distributed import as_completed

    t0 = time.perf_counter()
    client, _where = _client(None, workers)  # gyro_sweep's own local cluster
    cluster = client.cluster
    client.wait_for_workers(workers)
    startup = time.perf_counter() - t0
    try:
        points = point_dicts(camp)
        # warm: every worker has run one point (imports, scipy's first calls) before the clock starts
        client.run(run_points, points[:1], camp.mode, camp.monitor)
        size = default_batch(camp.mode, len(points), workers)
        batches = [points[i:i + size] for i in range(0, len(points), size)]
        t1 = time.perf_counter()
        futures = [client.submit(_task, b, camp.mode, camp.monitor, pure=False) for b in batches]
        n = 0
        for fut in as_completed(futures):
            rows = fut.result()
            assert all(r["status"] == "ok" for r in rows)
            n += len(rows)
        wall = time.perf_counter() - t1
        out = {"wall": wall, "startup": startup, "batch": size}
        if workers == 1:
            t2 = time.perf_counter()
            k = 500
            for fut in as_completed([client.submit(_noop, i, pure=False) for i in range(k)]):
                fut.result()
            out["noop_ms"] = (time.perf_counter() - t2) / k * 1e3
        return out
    finally:
        client.close()
        cluster.close()


def search(n: int) -> Dict[str, float]:
    """ms per point of the exact-cycle search, alone and in batches of 64, over the same n sets."""
    from gyro_sim.model.esg import EsgParams
    from gyro_sim.theory import exact, first_order

    def cold() -> None:  # both searches cache per set; each timing starts without either cache
        exact._cycles.cache_clear()
        first_order._cycles.cache_clear()

    side = max(1, int(round(n ** 0.5)))
    sets = [EsgParams(m21=0.02 + 0.18 * i / max(1, side - 1), m22=0.02 + 0.18 * j / max(1, n // side - 1))
            for i in range(side) for j in range(max(1, n // side))]
    exact.cycles_batch(sets[:2])  # warm
    t0 = time.perf_counter()
    for p in sets:
        cold()
        exact.cycles(p)
    alone = (time.perf_counter() - t0) / len(sets)
    cold()
    t0 = time.perf_counter()
    for i in range(0, len(sets), 64):
        exact.cycles_batch(sets[i:i + 64])
    batched = (time.perf_counter() - t0) / len(sets)
    return {"sets": len(sets), "alone_ms": alone * 1e3, "batch_ms": batched * 1e3}


def memory(points: int) -> Dict[str, float]:
    side = max(1, int(round(points ** 0.5)))
    doc = {"base": {"scenario": "moscow_stable"}, "mode": "theory",
           "axes": {"m21": {"linspace": [0.02, 0.2, side]}, "m22": {"linspace": [0.02, 0.2, max(1, points // side)]}}}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "mem.yaml"
        path.write_text(yaml.safe_dump(doc))
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "gyro_sim.app.sweep", str(path), "-o", str(Path(tmp) / "out"),
                               "--workers", "2", "--json", "--quiet"], cwd=REPO, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise SystemExit(proc.stderr)
        summary = json.loads(proc.stdout)
        size = (Path(tmp) / "out" / "results.parquet").stat().st_size
        journal = (Path(tmp) / "out" / "journal.jsonl").stat().st_size
    peak_mib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    return {"points": summary["points"], "ok": summary["ok"], "wall": wall, "peak_mib": peak_mib,
            "parquet_mib": size / 2 ** 20, "journal_mib": journal / 2 ** 20}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--theory", type=int, default=256, help="theory points (default 256)")
    ap.add_argument("--sim", type=int, default=6, help="sim points (default 6)")
    ap.add_argument("--search-sets", type=int, default=128, help="sets of the search timing (default 128)")
    ap.add_argument("--map-points", type=int, default=10000, help="points of the map run (default 10000; 0: none)")
    ap.add_argument("--json", action="store_true", help="JSON rows instead of the table")
    args = ap.parse_args()
    rows: List[Dict[str, Any]] = []
    for mode, n in (("theory", args.theory), ("sim", args.sim)):
        if n <= 0:
            continue
        camp = campaign(mode, n)
        points = point_dicts(camp)
        n = len(points)
        bare(camp, points[:1])  # warm, as the workers will be
        wall_bare = bare(camp, points)
        one = on_dask(camp, 1)
        two = on_dask(camp, 2)
        r1, r2 = n / one["wall"], n / two["wall"]
        rows.append({"case": mode, "points": n, "bare_pts_s": n / wall_bare, "dask1_pts_s": r1, "dask2_pts_s": r2,
                     "efficiency": r2 / (2 * r1), "overhead_ms_per_point": (one["wall"] - wall_bare) / n * 1e3,
                     "startup_s": two["startup"], "batch": one["batch"], "noop_task_ms": one.get("noop_ms")})
    found = search(args.search_sets) if args.search_sets else None
    mem = memory(args.map_points) if args.map_points else None
    if args.json:  # run_all.py's rows: benchmark, case, value, unit, note
        units = {"bare_pts_s": "points/s bare", "dask1_pts_s": "points/s 1 worker",
                 "dask2_pts_s": "points/s 2 workers", "efficiency": "scaling efficiency",
                 "overhead_ms_per_point": "ms Dask overhead/point", "noop_task_ms": "ms per no-op task",
                 "startup_s": "s cluster start-up"}
        out = [{"benchmark": "sweep", "case": f"{r['case']} ({r['points']} points)", "value": r[k], "unit": u,
                "note": ""} for r in rows for k, u in units.items() if r.get(k) is not None]
        if found:
            out += [{"benchmark": "sweep", "case": f"exact-cycle search ({found['sets']} sets)", "value": found[k],
                     "unit": u, "note": ""} for k, u in (("alone_ms", "ms/point alone"),
                                                         ("batch_ms", "ms/point in batches of 64"))]
        if mem:
            out += [{"benchmark": "sweep", "case": f"map ({mem['points']} theory points, 2 workers)",
                     "value": mem[k], "unit": u, "note": "polar base, (m21, m22)"}
                    for k, u in (("wall", "s wall"), ("peak_mib", "MiB peak RSS"))]
        print(json.dumps(out))
        return
    print(f"{'case':<8} {'points':>6} {'bare pts/s':>10} {'1 worker':>9} {'2 workers':>9} {'efficiency':>10} "
          f"{'overhead/pt':>12} {'no-op task':>10} {'start-up':>9}")
    for r in rows:
        print(f"{r['case']:<8} {r['points']:>6} {r['bare_pts_s']:>10.3f} {r['dask1_pts_s']:>9.3f} "
              f"{r['dask2_pts_s']:>9.3f} {r['efficiency']:>9.0%} {r['overhead_ms_per_point']:>9.1f} ms "
              f"{r['noop_task_ms']:>7.2f} ms {r['startup_s']:>7.1f} s")
    if found:
        print(f"exact-cycle search, {found['sets']} sets: {found['alone_ms']:.1f} ms a set alone, "
              f"{found['batch_ms']:.1f} ms a set in batches of 64 ({found['alone_ms'] / found['batch_ms']:.1f}x)")
    if mem:
        print(f"map: gyro_sweep, theory, {mem['points']} points ({mem['ok']} ok), 2 workers, in {mem['wall']:.0f} s: "
              f"peak RSS {mem['peak_mib']:.0f} MiB (largest process), results.parquet {mem['parquet_mib']:.1f} MiB, "
              f"journal {mem['journal_mib']:.1f} MiB")


if __name__ == "__main__":
    main()
