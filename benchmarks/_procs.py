"""Placing the processes of a running ``field sim`` on CPUs (Linux), for the field benchmarks.

Who is who, CPU and memory: ``field.proc_stats``.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Callable
from pathlib import Path

import _paths  # noqa: F401  (before any project import: see _paths.py)

from field.proc_stats import children, role


def two_cpus() -> tuple[int, int]:
    """Two CPUs this process may use: (the rest of the fleet's, the pinned robot's)."""
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        raise SystemExit("the 'own core' runs need 2 CPUs; this process may use 1")
    return cpus[0], cpus[1]


def robot_pids(parent: int, robot: str) -> list[int]:
    """The robot's node process under ``field sim`` (pid ``parent``) and its children."""
    for pid in children(parent):
        if role(pid) == robot:
            return [pid, *children(pid)]
    return []


def each_thread(pid: int, action: Callable[[int], object]) -> None:
    """``action(tid)`` for every thread of process ``pid`` now; a thread that ends
    meanwhile is skipped."""
    for task in Path(f"/proc/{pid}/task").iterdir():
        with contextlib.suppress(ProcessLookupError):
            action(int(task.name))


def pin(pids: list[int], cpu: int) -> None:
    """Every thread of ``pids`` onto ``cpu`` (threads made later inherit it)."""
    for pid in pids:
        each_thread(pid, lambda tid: os.sched_setaffinity(tid, {cpu}))


class Pinner(threading.Thread):
    """While ``field sim`` (pid ``parent``) runs, keeps ``robot``'s processes on ``cpu``
    (they appear after the start, its SLAM worker later still): every 0.5 s."""

    def __init__(self, parent: int, robot: str, cpu: int) -> None:
        super().__init__(name=f"pin-{robot}", daemon=True)
        self.parent, self.robot, self.cpu = parent, robot, cpu
        self.pinned: set[int] = set()
        self._done = threading.Event()

    def run(self) -> None:
        while not self._done.wait(0.5):
            pids = robot_pids(self.parent, self.robot)
            pin(pids, self.cpu)
            self.pinned.update(pids)

    def stop(self) -> set[int]:
        """Stop pinning; the pids it pinned (empty: the robot was never found)."""
        self._done.set()
        self.join(5)
        return self.pinned
