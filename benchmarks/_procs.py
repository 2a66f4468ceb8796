"""The processes of a running ``field sim``, from /proc (Linux), for the field benchmarks."""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Callable
from pathlib import Path

TICK = os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float | None:
    """CPU seconds (utime + stime) of process ``pid`` so far; None once it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / TICK


def children(pid: int) -> list[int]:
    """The child processes of ``pid`` (those its main thread started); [] once it is gone."""
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(p) for p in text.split()]


def role(pid: int) -> str | None:
    """``sim_hw``, the robot id of a ``field run <robot>/launch.yaml`` node, or None."""
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return None
    args = [a.decode() for a in argv if a]
    if "sim_hw" in args:
        return "sim_hw"
    if "run" in args and any(a.endswith("launch.yaml") for a in args):
        return Path(next(a for a in args if a.endswith("launch.yaml"))).parent.name
    return None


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
