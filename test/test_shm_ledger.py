"""The suite's clean-up of /dev/shm (test/shm_ledger.py): what its own killed processes left goes,
nothing else does."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest
from shm_ledger import SHM, ShmLedger, held_by, process_tree

pytestmark = pytest.mark.ros  # processes

# A named semaphore as multiprocessing makes one outside a fork (sem.mp-*, unlinked by its resource
# tracker when the process ends, unless a SIGKILL of the whole group takes the tracker too)
MAKER = ("import multiprocessing, time\n"
         "lock = multiprocessing.get_context('spawn').Lock()\n"
         "print(lock._semlock.name, flush=True)\n"
         "time.sleep(120)\n")


def _maker():
    proc = subprocess.Popen([sys.executable, "-c", MAKER], stdout=subprocess.PIPE, text=True, start_new_session=True)
    return proc, "sem." + proc.stdout.readline().strip().lstrip("/")


def test_only_files_of_noted_processes_that_no_one_holds_are_removed():
    ledger = ShmLedger()
    (ours, our_file), (alive, alive_file), (theirs, their_file) = _maker(), _maker(), _maker()
    try:
        assert our_file in held_by(process_tree(ours.pid))
        ledger.note(ours.pid)
        ledger.note(alive.pid)  # noted, and still running at the clean-up
        for proc in (ours, theirs):  # theirs: another program's, never noted
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
        assert all((SHM / f).exists() for f in (our_file, alive_file, their_file))
        assert ledger.stale() == [our_file]
        assert ledger.remove_stale() == [our_file]
        assert not (SHM / our_file).exists()
        assert (SHM / alive_file).exists() and (SHM / their_file).exists()
    finally:
        for proc in (ours, alive, theirs):
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(10)
            proc.stdout.close()
        for name in (alive_file, their_file):
            (SHM / name).unlink(missing_ok=True)
