"""Which /dev/shm files this test process's children created, so that only those are cleaned up.

Fast DDS keeps a segment per participant and per port (``fastrtps_*``, with an ``*_el`` file its
users hold open and a ``sem.fastrtps_*_mutex``), and multiprocessing's named semaphores are
``sem.mp-*``.  A process that dies by SIGKILL leaves its files behind.  Nothing in a file says who
made it, and another program on this machine (another copy of the suite, a pytest-xdist worker
beside this one) makes files of the same kinds, so the ledger notes the files that a process of
this test process holds (open or mapped: ``/proc/PID/fd``, ``/proc/PID/maps``), with its whole
process tree, just before the process is signalled (:class:`support.ProcessGroup` and the ros2
tools call :meth:`ShmLedger.note`).  At the end of the session :meth:`ShmLedger.remove_stale`
removes the noted files that appeared after the ledger was made and that no live process holds.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable, List, Set

__all__ = ["KINDS", "LEDGER", "ShmLedger", "held_by", "process_tree", "shm_files"]

SHM = Path("/dev/shm")
#: the prefixes of the files the suite's processes leave when killed
KINDS = ("fastrtps_", "sem.fastrtps_", "sem.mp-")


def shm_files() -> Set[str]:
    """The names of the files of :data:`KINDS` in /dev/shm now."""
    try:
        return {p.name for p in SHM.iterdir() if p.name.startswith(KINDS)}
    except OSError:
        return set()


def process_tree(pid: int) -> List[int]:
    """``pid`` and its live descendants (``/proc/PID/task/TID/children``)."""
    tree, todo = [], [pid]
    while todo:
        p = todo.pop()
        tree.append(p)
        try:
            tasks = os.listdir(f"/proc/{p}/task")
        except OSError:
            continue
        for tid in tasks:
            try:
                todo.extend(int(c) for c in Path(f"/proc/{p}/task/{tid}/children").read_text().split())
            except OSError:
                pass
    return tree


def _inodes_held(pids: Iterable[int]) -> Set[int]:
    """The inodes of the /dev/shm files that processes ``pids`` have open or mapped.

    By inode, not name: a named semaphore is mapped under the temporary name that sem_open
    created and linked to its final name (``sem.XXXXXX (deleted)`` in the maps)."""
    inodes: Set[int] = set()
    prefix = f"{SHM}/"
    for pid in pids:
        try:
            for fd in os.listdir(f"/proc/{pid}/fd"):
                try:
                    if os.readlink(f"/proc/{pid}/fd/{fd}").startswith(prefix):
                        inodes.add(os.stat(f"/proc/{pid}/fd/{fd}").st_ino)
                except OSError:
                    continue
            with open(f"/proc/{pid}/maps") as maps:
                for line in maps:
                    if prefix in line:
                        inodes.add(int(line.split(maxsplit=5)[4]))
        except OSError:
            continue  # gone meanwhile, or not ours to read
    return inodes


def held_by(pids: Iterable[int]) -> Set[str]:
    """The /dev/shm files of :data:`KINDS` that processes ``pids`` have open or mapped."""
    inodes = _inodes_held(pids)
    held = set()
    for name in shm_files():
        try:
            if (SHM / name).stat().st_ino in inodes:
                held.add(name)
        except OSError:
            continue
    return held


def _companions(name: str) -> List[str]:
    """A Fast DDS segment travels with its lock file and its mutex: the three names of ``name``'s."""
    base = name.removeprefix("sem.").removesuffix("_mutex").removesuffix("_el")
    if not base.startswith("fastrtps_"):
        return [name]
    return [base, base + "_el", "sem." + base + "_mutex"]


class ShmLedger:
    """The shared-memory files of this process's children, noted while they ran (module doc)."""

    def __init__(self) -> None:
        self.before = shm_files()
        self.noted: Set[str] = set()

    def note(self, pid: int) -> None:
        """Note the files held by ``pid`` and its descendants (call it before signalling them)."""
        for name in held_by(process_tree(pid)):
            self.noted.update(_companions(name))

    def stale(self) -> List[str]:
        """Noted files that appeared after the ledger was made, exist, and no live process holds."""
        candidates = {n for n in self.noted - self.before if (SHM / n).exists()}
        if not candidates:
            return []
        live = held_by(int(p) for p in os.listdir("/proc") if p.isdigit())
        # a segment in use keeps all three of its names: held is any of them held
        return sorted(n for n in candidates if not live.intersection(_companions(n)))

    def remove_stale(self) -> List[str]:
        """Remove :meth:`stale` files; the names removed."""
        removed = []
        for name in self.stale():
            try:
                (SHM / name).unlink()
                removed.append(name)
            except OSError:
                pass
        return removed


#: this process's ledger (made at the suite's start: test/conftest.py imports this module first)
LEDGER = ShmLedger()
