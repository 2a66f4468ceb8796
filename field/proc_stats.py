"""The processes of a running ``field sim``, read from /proc (Linux): who is who, CPU, memory.

Used by ``field soak`` (field/soak.py) and the field benchmarks. Every reader returns
``None`` (or ``[]``) once the process is gone: a process that ends between two
samples is not an error.
"""

from __future__ import annotations

import os
from pathlib import Path

#: the names (``/proc/<pid>/comm``) the node's ``spawn`` children give themselves, and
#: the role each is listed under (``child_role``)
CHILD_NAMES = {"field-devices": "devices", "field-slam": "worker", "field-reference": "reference"}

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


def name_process(name: str) -> None:
    """Name this process ``name`` (``/proc/self/comm``: ps, top and ``child_role``)."""
    Path("/proc/self/comm").write_text(name)


def child_role(pid: int) -> str | None:
    """A robot node's child process: its ``CHILD_NAMES`` role (field/device_host.py,
    field/slam_worker.py, field/reference_feed.py name their processes so),
    ``resource_tracker`` (multiprocessing's), ``child<pid>`` for another, or ``None``
    for a ``spawn`` child still starting (not named yet: it cannot be told apart)."""
    try:
        comm = Path(f"/proc/{pid}/comm").read_text().strip()
    except OSError:
        return None  # gone meanwhile
    if comm in CHILD_NAMES:
        return CHILD_NAMES[comm]
    text = " ".join(_argv(pid) or [])
    if "resource_tracker" in text:
        return "resource_tracker"
    if "spawn_main" in text:
        return None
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
            if (name := child_role(child)) is not None:
                out[f"{robot}/{name}"] = child
    return out
