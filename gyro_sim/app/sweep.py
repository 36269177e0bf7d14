"""``gyro_sweep``: a campaign of parameter sets on Dask distributed, resumable.

    gyro_sweep CAMPAIGN.yaml -o DIR [--scheduler tcp://HOST:PORT] [--workers N] [--max-points N] [--json]

The campaign file (:mod:`gyro_sim.campaign.spec`, ``docs/campaigns.md``) is
checked before anything starts: its size, counted from its axes, against
``--max-points``, then every axis value and draw; a bad one is one line on
stderr and exit status 2, with nothing written.  Points are made as the run
goes and go to the workers in batches (:func:`gyro_sim.campaign.evaluate.run_points`),
at most :data:`IN_FLIGHT_PER_WORKER` batches a worker submitted at once, so
memory is what is in flight whatever the campaign's size; each batch's rows
are journaled durably as it comes back (:mod:`gyro_sim.campaign.store`), so the
same command on the same DIR resumes where a killed run stopped (points
already journaled are skipped as the stream passes them), and
``DIR/results.parquet`` is rewritten from the journal at the end.

Without ``--scheduler`` (or ``DASK_SCHEDULER_ADDRESS``) a ``LocalCluster``
runs one single-threaded worker process per core (``--workers``), scheduler,
workers and dashboard on 127.0.0.1; the dashboard's address is one line on
stderr at the start.  Dask reruns the tasks of a worker that dies; a task
that keeps killing workers comes back as ``KilledWorker`` and its points are
recorded as errors.
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
import math
import os
import sys
import time
from pathlib import Path
from typing import Any, Dict, Iterator, List, Mapping, Optional, Sequence, TextIO

from gyro_sim.campaign.evaluate import run_points
from gyro_sim.campaign.spec import Campaign, Point, load_campaign
from gyro_sim.campaign.store import ResultsDir
from gyro_sim.cli import ArgumentParser, json_safe, run
from gyro_sim.errors import GyroSimError, ParamsError

__all__ = ["main", "run_campaign", "SweepProgress", "default_batch", "DEFAULT_MAX_POINTS", "IN_FLIGHT_PER_WORKER",
           "LOCAL_HOST"]

PROG = "gyro_sweep"
SCHEDULER_ENV = "DASK_SCHEDULER_ADDRESS"
#: seconds to reach an existing scheduler before giving up
CONNECT_TIMEOUT_S = 20
#: the local cluster's scheduler, workers and dashboard listen here only
LOCAL_HOST = "127.0.0.1"
#: --max-points' default.  A run holds only what is in flight and each done point's id and status
#: (about 0.2 kB), but results.parquet is built from every row at the end: measured here, a peak of
#: about 16 kB a theory point and 85 kB a point of mode both (its sim summary) while the table is
#: made, so 1.6 and 8.5 GB at this limit -- within a 2-core 24 GB machine beside its two workers.
DEFAULT_MAX_POINTS = 100_000
#: batches submitted and not yet back, per worker: enough that a worker never waits for the
#: client to make its next batch (64 theory points take ~5 ms to make, ~0.6 s to run)
IN_FLIGHT_PER_WORKER = 3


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
    p.add_argument("--max-points", type=int, metavar="N", default=DEFAULT_MAX_POINTS,
                   help=f"refuse a campaign of more points, counted from the file before anything is built "
                        f"(default {DEFAULT_MAX_POINTS:,}: what a 2-core 24 GB machine holds at the end)")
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
    """A Dask client: to ``scheduler``, else to a new LocalCluster of ``workers`` processes
    whose scheduler, workers and dashboard listen on :data:`LOCAL_HOST` only."""
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout=CONNECT_TIMEOUT_S), scheduler
        except (OSError, TimeoutError) as exc:
            raise GyroSimError(f"cannot reach the Dask scheduler {scheduler}: {exc}") from None
    n = workers or os.cpu_count() or 1
    # dashboard_address ":0" would bind every interface whatever host says
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host=LOCAL_HOST,
                           dashboard_address=f"{LOCAL_HOST}:0", silence_logs=logging.ERROR)
    return Client(cluster), f"local cluster, {n} worker processes"


def dashboard_line(client: Any) -> str:
    """The line gyro_sweep prints at the start: where the scheduler's dashboard answers."""
    try:
        link = client.dashboard_link
    except KeyError:  # a scheduler started with --no-dashboard has no such service
        link = None
    return f"{PROG}: Dask dashboard at {link}" if link else f"{PROG}: the Dask scheduler has no dashboard"


class _Todo:
    """The campaign's points not journaled yet, in batches of ``size``, made as they are asked for;
    the points already done are counted as the stream passes them."""

    def __init__(self, points: Iterator[Point], done: Mapping[str, str], size: int):
        self.points, self.done, self.size = points, done, size
        self.done_before = 0
        self.passed = 0  # points of the stream looked at so far
        self.seen_done: set = set()  # ids journaled before that are points of this campaign

    def __iter__(self) -> Iterator[List[Dict[str, Any]]]:
        batch: List[Dict[str, Any]] = []
        for p in self.points:
            self.passed += 1
            if p.id in self.done:
                self.done_before += 1
                self.seen_done.add(p.id)
                continue
            batch.append(_point_dict(p))
            if len(batch) == self.size:
                yield batch
                batch = []
        if batch:
            yield batch


def run_campaign(camp: Campaign, text: str, out: Path, scheduler: Optional[str] = None,
                 workers: Optional[int] = None, progress_stream: Optional[TextIO] = None) -> Dict[str, Any]:
    """Run what is not done yet of ``camp`` into ``out``; return the summary ``--json`` prints."""
    t0 = time.monotonic()
    results = ResultsDir(out, text)
    done = dict(results.status)  # journaled before this run
    total = camp.size
    progress = SweepProgress(progress_stream or sys.stderr, total, len(done), enabled=progress_stream is not None)
    todo: Optional[_Todo] = None
    client, where, n_workers = None, "nothing to run", 0

    def connect() -> None:
        nonlocal client, where, n_workers
        client, where = _client(scheduler, workers)
        if progress_stream is not None:
            print(dashboard_line(client), file=progress_stream, flush=True)
        n_workers = len(client.scheduler_info()["workers"]) or (workers or os.cpu_count() or 1)

    try:
        try:
            if total > len(done):
                connect()
            # the batch rule sees the points to run, as when they were listed first
            size = camp.batch or default_batch(camp.mode, total - len(done),
                                               n_workers or workers or os.cpu_count() or 1)
            todo = _Todo(camp.iter_points(), done, size)
            batches = iter(todo)
            if client is None:  # every point looked journaled: the stream says whether one is not
                first = next(batches, None)
                if first is None:
                    batches = iter(())
                else:
                    connect()
                    batches = itertools.chain([first], batches)
            if client is not None:
                _submit_all(client, batches, camp, n_workers * IN_FLIGHT_PER_WORKER, results, progress)
        finally:
            if client is not None:
                client.close()
                cluster = getattr(client, "cluster", None)
                if cluster is not None:
                    cluster.close()
        progress.update(0, 0, final=True)
    finally:
        passed = todo.passed if todo is not None else 0
        seen = todo.seen_done if todo is not None else frozenset()

        def keep(row: Mapping[str, Any]) -> bool:
            """A point of this campaign: run now, or journaled before and met in the stream, or
            beyond where an interrupted stream stopped (kept as it was)."""
            return row["id"] not in done or row["id"] in seen or passed <= row["index"] < total

        table = results.compact(camp.metadata(), keep=keep)
        results.close()
    counts = {"ok": 0, "error": 0}
    for pid, status in results.status.items():
        if pid not in done or pid in todo.seen_done:
            counts["ok" if status == "ok" else "error"] += 1
    ran = progress.done
    wall = time.monotonic() - t0
    return {
        "campaign": str(camp.source),
        "mode": camp.mode,
        "points": total,
        "done_before": todo.done_before,
        "ran": ran,
        "ok": counts["ok"],
        "error": counts["error"],
        "missing": total - counts["ok"] - counts["error"],
        "wall_s": wall,
        "points_per_s": ran / wall if wall > 0 else math.nan,
        "scheduler": where,
        "workers": n_workers,
        "results": str(table),
    }


def _submit_all(client: Any, batches: Iterator[List[Dict[str, Any]]], camp: Campaign, in_flight: int,
                results: ResultsDir, progress: SweepProgress) -> None:
    """Submit ``batches`` keeping at most ``in_flight`` of them out; journal each as it comes back."""
    from distributed import as_completed

    pending: Dict[Any, List[Dict[str, Any]]] = {}
    queue = as_completed()

    def submit_next() -> None:
        batch = next(batches, None)
        if batch is not None:
            fut = client.submit(_task, batch, camp.mode, camp.monitor, pure=False)
            pending[fut] = batch
            queue.add(fut)

    for _ in range(in_flight):
        submit_next()
    for fut in queue:
        batch = pending.pop(fut)
        try:
            rows = fut.result()
        except Exception as exc:  # noqa: BLE001 - KilledWorker and the like: recorded, not fatal
            rows = _failed_rows(batch, exc)
        new = results.append(rows)
        progress.update(new, sum(1 for r in rows if r["status"] != "ok"))
        fut.release()
        submit_next()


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
    if args.max_points < 1:
        raise ParamsError(f"--max-points must be a positive number, got {args.max_points}")
    camp = load_campaign(args.campaign, max_points=args.max_points)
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
