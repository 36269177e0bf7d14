"""``gyro_sweep``: a campaign of parameter sets on Dask distributed, resumable.

    gyro_sweep CAMPAIGN.yaml -o DIR [--scheduler tcp://HOST:PORT] [--workers N] [--json]

The campaign file (:mod:`gyro_sim.campaign.spec`, ``docs/campaigns.md``) is
checked and every point resolved before anything starts; a bad one is one
line on stderr and exit status 2.  Points go to the workers in batches
(:func:`gyro_sim.campaign.evaluate.run_points`); each batch's rows are
journaled durably as it comes back (:mod:`gyro_sim.campaign.store`), so the
same command on the same DIR resumes where a killed run stopped, and
``DIR/results.parquet`` is rewritten from the journal at the end.

Without ``--scheduler`` (or ``DASK_SCHEDULER_ADDRESS``) a ``LocalCluster``
runs one single-threaded worker process per core (``--workers``).  Dask
reruns the tasks of a worker that dies; a task that keeps killing workers
comes back as ``KilledWorker`` and its points are recorded as errors.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, TextIO

from gyro_sim.campaign.evaluate import run_points
from gyro_sim.campaign.spec import Campaign, load_campaign
from gyro_sim.campaign.store import ResultsDir
from gyro_sim.cli import ArgumentParser, json_safe, run
from gyro_sim.errors import GyroSimError, ParamsError

__all__ = ["main", "run_campaign", "SweepProgress", "default_batch"]

PROG = "gyro_sweep"
SCHEDULER_ENV = "DASK_SCHEDULER_ADDRESS"
#: seconds to reach an existing scheduler before giving up
CONNECT_TIMEOUT_S = 20


def _parser() -> ArgumentParser:
    p = ArgumentParser(
        prog=PROG,
        description="Run a campaign (a grid or Monte Carlo over simulator parameters; theory, headless "
                    "simulation or both) on Dask distributed; write DIR/results.parquet. Rerun on the "
                    "same DIR to resume.",
        epilog="Campaign schema: docs/campaigns.md. Maps: gyro_plot sweep DIR.")
    p.add_argument("campaign", type=Path, metavar="CAMPAIGN.yaml", help="the campaign file")
    p.add_argument("-o", "--output", type=Path, metavar="DIR", required=True,
                   help="results directory (created; an existing one of the same campaign is resumed)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", default=None,
                   help=f"an existing Dask scheduler (default: ${SCHEDULER_ENV}, else a local cluster)")
    p.add_argument("--workers", type=int, metavar="N", default=None,
                   help="local cluster: worker processes (default: one per core)")
    p.add_argument("--json", action="store_true", help="print a summary as JSON at the end")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    return p


class SweepProgress:
    """Points done, rate and ETA: one redrawn line on a terminal, plain lines every few seconds elsewhere."""

    def __init__(self, stream: TextIO, total: int, already: int, enabled: bool = True):
        self.stream, self.total, self.already = stream, total, already
        self.enabled = enabled
        self.tty = enabled and stream.isatty()
        self.t0 = time.monotonic()
        self._last = 0.0
        self.done = 0
        self.errors = 0

    def update(self, new: int, errors: int, final: bool = False) -> None:
        self.done += new
        self.errors += errors
        if not self.enabled:
            return
        now = time.monotonic()
        if not final and now - self._last < (0.1 if self.tty else 2.0):
            return
        self._last = now
        elapsed = max(1e-9, now - self.t0)
        rate = self.done / elapsed
        left = self.total - self.already - self.done
        eta = "--" if rate <= 0 else _duration(left / rate)
        count = self.already + self.done
        text = (f"{count}/{self.total} points, {rate:.2f} points/s, ETA {eta}"
                + (f", {self.errors} failed" if self.errors else ""))
        if self.tty:
            width = 30
            filled = int(width * min(1.0, count / max(1, self.total)))
            self.stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {text}   ")
            if final:
                self.stream.write("\n")
        else:
            self.stream.write(f"{PROG}: {text}\n")
        self.stream.flush()


def _duration(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def default_batch(mode: str, points: int, workers: int) -> int:
    """Points per task: one for simulations (seconds each, so Dask's few ms do not matter and a
    killed worker loses little); for theory, enough to keep Dask's per-task cost small while
    every worker still gets at least eight tasks, and up to 64 points, whose exact-cycle searches
    run as one vectorised integration (exact.cycles_batch: 10 ms a point from 64 on, against
    26 ms in batches of 16, under load here)."""
    if mode != "theory":
        return 1
    return max(1, min(64, points // max(1, 8 * workers)))


def _task(points: List[Dict[str, Any]], mode: str, options: Dict[str, Any]) -> List[Dict[str, Any]]:
    """One Dask task: a batch of points on whichever worker runs it."""
    try:
        from distributed import get_worker

        worker = get_worker().address
    except (ImportError, ValueError):
        worker = f"pid {os.getpid()}"
    return run_points(points, mode, options, worker=worker)


def _point_dict(p: Any) -> Dict[str, Any]:
    return {"id": p.id, "index": p.index, "axes": p.axes, "values": p.values, "revolutions": p.revolutions}


def _failed_rows(batch: Sequence[Mapping[str, Any]], exc: BaseException) -> List[Dict[str, Any]]:
    """Rows for a batch whose task itself failed (say, it kept killing its workers)."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return [{"id": p["id"], "index": p["index"], "status": "error", "error": f"{type(exc).__name__}: {text}",
             "error_where": "dask", "wall_s": None, "worker": None, "axes": dict(p["axes"]),
             "params": dict(p["values"])} for p in batch]


def _client(scheduler: Optional[str], workers: Optional[int]):
    """A Dask client: to ``scheduler``, else to a new LocalCluster of ``workers`` processes."""
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout=CONNECT_TIMEOUT_S), scheduler
        except (OSError, TimeoutError) as exc:
            raise GyroSimError(f"cannot reach the Dask scheduler {scheduler}: {exc}") from None
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                           silence_logs=logging.ERROR)
    return Client(cluster), f"local cluster, {n} worker processes"


def run_campaign(camp: Campaign, text: str, out: Path, scheduler: Optional[str] = None,
                 workers: Optional[int] = None, progress_stream: Optional[TextIO] = None) -> Dict[str, Any]:
    """Run what is not done yet of ``camp`` into ``out``; return the summary ``--json`` prints."""
    t0 = time.monotonic()
    results = ResultsDir(out, text)
    done_before = len(results.done() & {p.id for p in camp.points})
    todo = [_point_dict(p) for p in camp.points if p.id not in results.done()]
    where = "nothing to run"
    n_workers = 0
    progress = SweepProgress(progress_stream or sys.stderr, len(camp.points), done_before,
                             enabled=progress_stream is not None)
    try:
        if todo:
            from distributed import as_completed

            client, where = _client(scheduler, workers)
            try:
                n_workers = len(client.scheduler_info()["workers"]) or (workers or os.cpu_count() or 1)
                size = camp.batch or default_batch(camp.mode, len(todo), n_workers)
                batches = [todo[i:i + size] for i in range(0, len(todo), size)]
                futures = {client.submit(_task, b, camp.mode, camp.monitor, pure=False): b for b in batches}
                for fut in as_completed(futures):
                    try:
                        rows = fut.result()
                    except Exception as exc:  # noqa: BLE001 - KilledWorker and the like: recorded, not fatal
                        rows = _failed_rows(futures[fut], exc)
                    new = results.append(rows)
                    progress.update(new, sum(1 for r in rows if r["status"] != "ok"))
                    fut.release()
            finally:
                client.close()
                cluster = getattr(client, "cluster", None)
                if cluster is not None:
                    cluster.close()
        progress.update(0, 0, final=True)
    finally:
        table = results.compact(camp.metadata(), order=[p.id for p in camp.points])
        results.close()
    rows = [results.rows[p.id] for p in camp.points if p.id in results.rows]
    ran = progress.done
    wall = time.monotonic() - t0
    return {
        "campaign": str(camp.source),
        "mode": camp.mode,
        "points": len(camp.points),
        "done_before": done_before,
        "ran": ran,
        "ok": sum(1 for r in rows if r["status"] == "ok"),
        "error": sum(1 for r in rows if r["status"] != "ok"),
        "missing": len(camp.points) - len(rows),
        "wall_s": wall,
        "points_per_s": ran / wall if wall > 0 else math.nan,
        "scheduler": where,
        "workers": n_workers,
        "results": str(table),
    }


def main(argv: Optional[Sequence[str]] = None) -> None:
    parser = _parser()
    args = parser.parse_args(sys.argv[1:] if argv is None else list(argv))

    def body() -> int:
        return _body(args)

    run(PROG, body)


def _body(args: argparse.Namespace) -> int:
    if args.workers is not None and args.workers < 1:
        raise ParamsError(f"--workers must be a positive number, got {args.workers}")
    scheduler = args.scheduler or os.environ.get(SCHEDULER_ENV) or None
    if scheduler and args.workers is not None:
        raise ParamsError("--workers is for the local cluster; an existing scheduler has its own workers")
    camp = load_campaign(args.campaign)
    text = args.campaign.read_text(encoding="utf-8")
    summary = run_campaign(camp, text, args.output, scheduler, args.workers,
                           progress_stream=None if args.quiet else sys.stderr)
    if args.json:
        print(json.dumps(json_safe(summary), indent=2, allow_nan=False))
    else:
        print(f"{PROG}: {summary['ok']} ok, {summary['error']} failed of {summary['points']} points "
              f"({summary['done_before']} done before); {summary['results']}")
    return 0


if __name__ == "__main__":  # the guard a LocalCluster's spawned workers need
    main()
