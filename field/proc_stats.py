"""The processes of a running ``field sim``, read from /proc (Linux): who is who, CPU, memory.

Used by ``field soak`` (field/soak.py) and the field benchmarks. Every reader returns
``None`` (or ``[]``) once the process is gone: a process that ends between two
samples is not an error.
"""

from __future__ import annotations

import os
from pathlib import Path

TICK = os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float | None:
    """CPU seconds (utime + stime) of process ``pid`` so far."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / TICK


def rss_mb(pid: int) -> float | None:
    """Resident set size of process ``pid`` (``VmRSS``), MB."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def children(pid: int) -> list[int]:
    """The child processes of ``pid`` (those its main thread started)."""
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(p) for p in text.split()]


def _argv(pid: int) -> list[str] | None:
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return None
    return [a.decode(errors="replace") for a in argv if a]


def role(pid: int) -> str | None:
    """``sim_hw``, the robot id of a ``field run <robot>/launch.yaml`` node, or None."""
    args = _argv(pid)
    if args is None:
        return None
    if "sim_hw" in args:
        return "sim_hw"
    if "run" in args and any(a.endswith("launch.yaml") for a in args):
        return Path(next(a for a in args if a.endswith("launch.yaml"))).parent.name
    return None


def child_role(pid: int) -> str:
    """A robot node's child process: ``worker`` (the SLAM job worker, a multiprocessing
    ``spawn`` child), ``resource_tracker`` (multiprocessing's), else ``child<pid>``."""
    text = " ".join(_argv(pid) or [])
    if "resource_tracker" in text:
        return "resource_tracker"
    if "spawn_main" in text:
        return "worker"
    return f"child{pid}"


def robot_processes(parent: int) -> dict[str, int]:
    """Each robot node under ``field sim`` (pid ``parent``) as ``<robot>``, and its child
    processes as ``<robot>/<child_role>``."""
    out: dict[str, int] = {}
    for pid in children(parent):
        robot = role(pid)
        if robot is None or robot == "sim_hw":
            continue
        out[robot] = pid
        for child in children(pid):
            out[f"{robot}/{child_role(child)}"] = child
    return out
