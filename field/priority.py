"""Scheduling priority of the robot node's estimator thread and of Zenoh's threads
(``runtime`` config).

A detection needs 5-10 ms of CPU (benchmarks/field_compute.py) but, on a shared
2-core machine, waits behind the other processes (the SLAM worker's registrations,
the emulated hardware, another robot) for several times that. Linux schedules
threads, not processes, so the estimator thread alone can be favoured:

- ``estimator_nice``: its niceness (−20 … 19, per thread on Linux: ``setpriority`` on
  its thread id); a negative value weighs it above every niceness-0 thread;
- ``estimator_realtime``: ``SCHED_FIFO`` at that priority (1 … 99, with
  ``SCHED_RESET_ON_FORK``: threads and processes it starts get normal scheduling). It
  then runs whenever it is runnable, ahead of every normal thread on its CPU —
  including the kernel's network softirq threads and the SLAM worker — until it
  blocks (on the event queue, the GIL or a lock); a long event is bounded only by the
  kernel's real-time throttling (``sched_rt_runtime_us``, 95 % of each second by
  default). It does not shorten its waits for the GIL: a reader thread or Zenoh
  callback holding it keeps it up to ``gil_switch_interval_s``.

Not the device reader threads: when detections still had one (they are pulled by the
estimator thread now, field/inputs.py), giving it the same SCHED_FIFO (tried ad hoc,
default fleet, a camera's 50 ms latency) cut the in-node p99 from 15-20 / 12-13 ms to
7-11 / 10-13 ms over three runs each, but the detection-to-estimate p99 seen by a
subscriber rose from 20-38 to 40-44 ms (benchmarks/field.py): the estimator then
started on a burst's first detection and starved the normal Zenoh thread delivering
the rest of the burst.

``zenoh_realtime``: ``SCHED_FIFO`` at that priority for Zenoh's threads in the process:
the runtime's (named ``rx-N``, ``tx-N``, ``net-N``, ``acc-N``, ``app-N``: the Rust
runtime that receives and sends every sample) and the threads that take the node's
subscriptions (``zrx-*``: the sim clock, the detections, the links;
drivers/zenoh_receiver.py). With only the estimator at SCHED_FIFO, these normal
threads wait behind it (and the other robot's) for a CPU; above its priority they
preempt it, so the detections' wake-up, link frames and acks reach the queue while it
works. On a busy 2-core host (the emulated fleet, a camera's latency;
benchmarks/field.py and three ad hoc alternating runs) it cut the lidar robot's
in-node p99 in four runs of four (to 35-49 from 48-88 ms). The receiving threads are
the node's own because zenoh-python runs a subscriber's callback on an unnamed thread
of its own at normal scheduling, which this could not tell from the others: under
``node_realtime`` it ran below the estimator, and a detection waited there for it. In
ad hoc runs (quiet host, the robot configs' runtime, sim_hw's Zenoh threads and the
observer at 12) the transit in was p99 19-22 ms in three runs with those callbacks
and 5-9 ms in two with the node's receiving threads, and the p99 seen by a subscriber
22-32 and 12-18 ms. It does not shorten the hop before the robot: the sender's
threads (the emulated detector's process, at normal priority) still wait behind the
favoured threads. The receiving threads still take the GIL, for at most
``gil_switch_interval_s`` behind the estimator. The runtime starts its pools lazily
(the receive threads with the first connection), so ``ThreadFavour.update`` is called
again and again (``field run`` does every 0.2 s) and gives each Zenoh thread it has
not seen yet the priority.

``node_realtime``: ``SCHED_FIFO`` at that priority, below the estimator's, for every
other thread of the node process (the drivers' readers, the bridges, the SLAM job
results, the run loop; ``ThreadFavour.update`` takes each as it appears). Every thread
of the node takes the GIL, so a normal thread holding it, preempted by the other
robot's real-time threads, held up the estimator and Zenoh's threads behind it (a
priority inversion through the GIL: the ``blocked`` time and the transit in of
benchmarks/field.py). With every thread of the node real-time, a GIL holder is never
starved by normal work on the machine. In two alternating ad hoc pairs (the default
fleet at 1x, a camera's latency, estimators at 10 and Zenoh's threads at 11; the
benchmark's own run function) it cut the p99 seen by a subscriber from 71-72 / 62-68
to 42-48 / 49-54 ms (lidar / wheel-GPS robot) and the in-node p99 from 45-56 / 24-33
to 16-28 / 16-20 ms; sim_hw, now the only normal process left to the robots' CPUs,
fell to 0.93-0.94 of real time.

A negative niceness needs ``CAP_SYS_NICE`` or a ``RLIMIT_NICE`` allowing it
(``LimitNICE=`` in a systemd unit), a real-time priority ``CAP_SYS_NICE`` or
``RLIMIT_RTPRIO`` (``LimitRTPRIO=``) and, where the kernel groups real-time time by
cgroup, a real-time budget for the service's cgroup. :func:`check_priority` tries the
settings in a throwaway thread, so ``field run`` refuses to start (before it opens
anything) with a :class:`PriorityError` naming what failed and the fix.
"""

from __future__ import annotations

import os
import re
import threading
from pathlib import Path

from field.config import RuntimeConfig

_FIX = (
    "fix: give the process CAP_SYS_NICE (run as root, or AmbientCapabilities=CAP_SYS_NICE "
    "in its systemd unit) or a matching limit (LimitNICE= / LimitRTPRIO=; where real-time "
    "time is grouped by cgroup, also a real-time budget for its cgroup), or remove "
    "runtime.{key} from the config"
)


#: the names (``comm``) of Zenoh's runtime threads (zenoh 1.x: ZRuntime's pools), and
#: of the threads that take the node's subscriptions (drivers/zenoh_receiver.py:
#: ``zrx-<what>``; the sim clock, the detections, the links), favoured with them
ZENOH_THREAD = re.compile(r"(rx|tx|net|acc|app)-\d+|zrx-.+")
TASKS = Path("/proc/self/task")


class PriorityError(RuntimeError):
    """The thread's priority could not be set; the message says which and the fix."""


def _realtime(tid: int, priority: int, what: str, key: str) -> None:
    policy = os.SCHED_FIFO | os.SCHED_RESET_ON_FORK
    try:
        os.sched_setscheduler(tid, policy, os.sched_param(priority))
    except PermissionError as exc:
        raise PriorityError(
            f"cannot give {what} SCHED_FIFO priority {priority}: {exc.strerror}; "
            + _FIX.format(key=key)
        ) from exc


def zenoh_threads(pid: int | None = None) -> dict[int, str]:
    """Zenoh's runtime threads in this process (or in process ``pid``) now: thread id ->
    name; none once that process is gone."""
    return {tid: name for tid, name in _threads(pid).items() if ZENOH_THREAD.fullmatch(name)}


def _threads(pid: int | None = None) -> dict[int, str]:
    """Every thread of this process (or of process ``pid``) now: id -> name."""
    found: dict[int, str] = {}
    tasks = TASKS if pid is None else Path(f"/proc/{pid}/task")
    try:
        listing = list(tasks.iterdir())
    except OSError:  # the process ended
        return found
    for task in listing:
        try:
            found[int(task.name)] = (task / "comm").read_text().strip()
        except OSError:  # the thread ended meanwhile
            continue
    return found


class ThreadFavour:
    """Gives Zenoh's runtime threads ``runtime.zenoh_realtime`` and every other thread of
    this process still at normal scheduling ``runtime.node_realtime`` (each ``None``:
    left alone), as they appear; ``favoured``: every thread it set so far (id -> name).
    A thread that set its own policy (the estimator's) keeps it."""

    def __init__(self, runtime: RuntimeConfig) -> None:
        self.priority = runtime.zenoh_realtime
        self.node_priority = runtime.node_realtime
        self.favoured: dict[int, str] = {}

    def update(self) -> dict[int, str]:
        """Favour the threads not seen before; those (``PriorityError`` if refused)."""
        new: dict[int, str] = {}
        if self.priority is not None:
            zenoh = {t: n for t, n in zenoh_threads().items() if self.favoured.get(t) != n}
            for tid, name in zenoh.items():
                _realtime(tid, self.priority, f"Zenoh's thread {name}", "zenoh_realtime")
                self.favoured[tid] = new[tid] = name
        if self.node_priority is not None:
            for tid, name in _threads().items():
                if tid in self.favoured or _policy(tid) != os.SCHED_OTHER:
                    continue
                _realtime(tid, self.node_priority, f"the node's thread {name}", "node_realtime")
                self.favoured[tid] = new[tid] = name
        return new


def _policy(tid: int) -> int:
    try:
        return os.sched_getscheduler(tid) & ~os.SCHED_RESET_ON_FORK
    except OSError:  # the thread ended meanwhile
        return -1


def favour_this_thread(runtime: RuntimeConfig) -> None:
    """Give the calling thread ``runtime.estimator_nice`` and ``estimator_realtime``
    (each ``None``: left as it is); :class:`PriorityError` if one is refused."""
    tid = threading.get_native_id()
    if runtime.estimator_nice is not None:
        try:
            os.setpriority(os.PRIO_PROCESS, tid, runtime.estimator_nice)
        except PermissionError as exc:
            raise PriorityError(
                f"cannot set the estimator thread's niceness to {runtime.estimator_nice}: "
                f"{exc.strerror}; " + _FIX.format(key="estimator_nice")
            ) from exc
    if runtime.estimator_realtime is not None:
        _realtime(tid, runtime.estimator_realtime, "the estimator thread", "estimator_realtime")


def check_priority(runtime: RuntimeConfig) -> None:
    """Raise :class:`PriorityError` now if ``favour_this_thread(runtime)`` or
    ``ThreadFavour.update`` would: the settings are tried in a throwaway thread (the
    caller's own thread is untouched)."""
    wanted = (runtime.estimator_nice, runtime.estimator_realtime, runtime.zenoh_realtime,
              runtime.node_realtime)  # fmt: skip
    if all(value is None for value in wanted):
        return
    errors: list[PriorityError] = []

    def attempt() -> None:
        try:
            favour_this_thread(runtime)
            tid = threading.get_native_id()
            if runtime.zenoh_realtime is not None:
                _realtime(tid, runtime.zenoh_realtime, "Zenoh's threads", "zenoh_realtime")
            if runtime.node_realtime is not None:
                _realtime(tid, runtime.node_realtime, "the node's threads", "node_realtime")
        except PriorityError as exc:
            errors.append(exc)

    probe = threading.Thread(target=attempt, name="priority-check")
    probe.start()
    probe.join()
    if errors:
        raise errors[0]
