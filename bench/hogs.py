"""CPU hogs for the benchmarks that measure under load: busy loops, stopped whatever happens.

Each hog runs under ``timeout`` so that it ends by itself even if the benchmark is killed;
it is stopped with SIGTERM, which ``timeout`` passes on to the loop (SIGKILL would kill
``timeout`` alone and leave the loop running).
"""

from __future__ import annotations

import contextlib
import subprocess
import sys
from typing import Iterator, List

__all__ = ["cpu_hogs", "start_hogs", "stop_hogs"]


def start_hogs(count: int, limit_s: float) -> List[subprocess.Popen]:
    """``count`` busy loops, each ending by itself after ``limit_s``."""
    return [subprocess.Popen(["timeout", str(limit_s), sys.executable, "-c", "while True: pass"])
            for _ in range(count)]


def stop_hogs(hogs: List[subprocess.Popen]) -> None:
    for h in hogs:
        h.terminate()
    for h in hogs:
        h.wait()


@contextlib.contextmanager
def cpu_hogs(count: int, limit_s: float) -> Iterator[List[subprocess.Popen]]:
    """``count`` busy loops for the ``with`` block."""
    hogs = start_hogs(count, limit_s)
    try:
        yield hogs
    finally:
        stop_hogs(hogs)
