"""Scheduling priority of one thread: the robot node's estimator (``runtime`` config).

A detection needs about 8 ms of CPU (benchmarks/field_compute.py) but, on a shared
2-core machine, waits behind the other processes (the SLAM worker's registrations,
the emulated hardware, another robot) for several times that. Linux schedules
threads, not processes, so the estimator thread alone can be favoured:

- ``nice``: its niceness (−20 … 19, per thread on Linux: ``setpriority`` on its
  thread id); a negative value weighs it above every niceness-0 thread;
- ``realtime``: ``SCHED_FIFO`` at that priority (1 … 99): it runs as soon as it is
  runnable and is never preempted by a normal thread. It sleeps on the event queue
  and on the GIL, so it cannot spin; the kernel's real-time throttling
  (``sched_rt_runtime_us``, 95 % by default) keeps a share for everything else.

A negative niceness and any real-time priority need ``CAP_SYS_NICE`` (root, or e.g.
``AmbientCapabilities=CAP_SYS_NICE`` in the robot's systemd unit, or an ``rtprio``
limit in limits.conf); without it :func:`favour_this_thread` raises
:class:`PriorityError` saying so, and the node does not start.
"""

from __future__ import annotations

import os
import threading

from field.config import RuntimeConfig


class PriorityError(RuntimeError):
    """The thread's priority could not be set; the message says why and the fix."""


def favour_this_thread(runtime: RuntimeConfig) -> None:
    """Give the calling thread ``runtime.estimator_nice`` and ``estimator_realtime``
    (each ``None``: left as it is)."""
    nice, realtime = runtime.estimator_nice, runtime.estimator_realtime
    tid = threading.get_native_id()
    try:
        if nice is not None:
            os.setpriority(os.PRIO_PROCESS, tid, nice)
        if realtime is not None:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(realtime))
    except PermissionError as exc:
        raise PriorityError(
            f"cannot set the estimator thread's priority (nice={nice}, realtime={realtime}): "
            f"{exc.strerror}; fix: grant the process CAP_SYS_NICE (run as root, or "
            "AmbientCapabilities=CAP_SYS_NICE in its systemd unit), or remove "
            "runtime.estimator_nice / runtime.estimator_realtime from the config"
        ) from exc
