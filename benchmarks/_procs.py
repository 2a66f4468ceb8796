"""The processes of a running ``field sim``, from /proc (Linux), for the field benchmarks."""

from __future__ import annotations

from pathlib import Path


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
