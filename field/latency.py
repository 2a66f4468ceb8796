"""Where a detection's latency goes inside the node (wall time, for diagnosis only).

For every detection the node notes three wall-clock instants (``time.perf_counter``:
latency inside one process, independent of the sim clock's 5 ms ticks):

- *received*: it was queued for the estimator: by a bridge, a reader thread after
  ``handoff`` = received - its arrival on the driver's receiving thread, or, for the
  Zenoh detections driver the estimator pulls (``field.inputs``), on that thread
  (``handoff`` 0). It arrived ``transit`` after the publisher's ``put`` (its HLC
  timestamp, real time: on one host exact to the clock's resolution;
  drivers/zenoh_config.py ``published_at``);
- *dequeued*: the estimator thread took it off the event queue;
- *published*: its target's fast estimate went out (``Outputs.after_detections``),
  during an event the estimator thread started at *event start*.

``queue`` = dequeued - received (waiting behind the event being processed and the
other urgent events), ``hold`` = published - dequeued, split into ``wait`` (dequeued
to the start of the event that released it: SLAM's horizon had not reached the
stamp) and ``process`` (the rest: that event's SLAM work before the release, the
SLAM marginal, the detection update and the publication). ``event_wall`` and
``event_cpu`` are the releasing event from its start to the publication, in wall
time and in the estimator thread's CPU time (``time.thread_time``), and
``event_offcpu`` their difference per detection: time the thread spent off a CPU —
waiting for a CPU, for the GIL (held by a reader or a receiving thread), for a
lock (the recorder's, which reader threads take to log raw frames) or for I/O.
``event_runq`` is the part of it the thread spent runnable, waiting for a CPU (the
kernel's run delay, ``/proc/thread-self/schedstat``; absent where Linux has no
schedstats): what other processes and threads cost it; ``event_blocked``, the rest
of ``event_offcpu``, is the GIL, a lock or I/O, i.e. this process's own threads.
The node also times
every event it processes, per kind (``service``): a long event is what a detection
that arrives during it waits for, and the garbage collector's pauses (``gc/gen<k>``:
they stop every thread of the process). Nothing here changes an estimate;
``snapshot()`` gives percentiles for the node's health record (``latency``).
"""

from __future__ import annotations

import gc
import os
import threading
import time
from collections import defaultdict, deque
from pathlib import Path

import numpy as np

#: samples kept per series (a sliding window: about a minute of detections)
WINDOW = 2048


#: the kernel's per-thread scheduler statistics (ns on a CPU, ns runnable waiting, slices)
SCHEDSTAT = Path("/proc/thread-self/schedstat")


def run_delay() -> float | None:
    """Seconds the calling thread has spent runnable but waiting for a CPU, or ``None``
    where the kernel does not report it (not Linux, or no schedstats)."""
    try:
        return int(SCHEDSTAT.read_bytes().split()[1]) * 1e-9
    except (OSError, IndexError, ValueError):
        return None


class ThreadRunDelay:
    """``run_delay()`` of the calling thread through a file kept open: one ``pread`` per
    call (about 1 µs, against 10 µs to open the file each time: the estimator thread asks
    twice per event, a thousand events a second). A call from another thread reopens it
    for that thread; ``None`` where the kernel does not report it."""

    def __init__(self) -> None:
        self._fd: int | None = None
        self._tid: int | None = None

    def __call__(self) -> float | None:
        tid = threading.get_native_id()
        if tid != self._tid:
            self.close()
            self._tid = tid
            try:
                self._fd = os.open(SCHEDSTAT, os.O_RDONLY)
            except OSError:
                return None
        if self._fd is None:
            return None
        try:
            return int(os.pread(self._fd, 64, 0).split()[1]) * 1e-9
        except (OSError, IndexError, ValueError):
            return None

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def wall() -> float:
    """Wall seconds for in-process intervals (not a stamp)."""
    return time.perf_counter()


def _summary(samples: deque[float]) -> dict[str, float]:
    if not samples:
        return {"n": 0}
    ms = 1000.0 * np.fromiter(samples, dtype=float, count=len(samples))
    p50, p99, top = np.percentile(ms, (50.0, 99.0, 100.0))  # one sort (the estimator's time)
    return {"n": int(ms.size), "p50_ms": float(p50), "p99_ms": float(p99), "max_ms": float(top)}


class LatencyProbe:
    """Per-detection and per-event wall timings (thread-safe enough: deques, GIL)."""

    def __init__(self, dt: float) -> None:
        self._dt = dt
        self._received: dict[tuple[str, int], float] = {}
        self._dequeued: dict[tuple[str, int], float] = {}
        self.transit: deque[float] = deque(maxlen=WINDOW)
        self.handoff: deque[float] = deque(maxlen=WINDOW)
        self.queue: deque[float] = deque(maxlen=WINDOW)
        self.hold: deque[float] = deque(maxlen=WINDOW)
        self.total: deque[float] = deque(maxlen=WINDOW)
        self.wait: deque[float] = deque(maxlen=WINDOW)
        self.process: deque[float] = deque(maxlen=WINDOW)
        self.event_wall: deque[float] = deque(maxlen=WINDOW)
        self.event_cpu: deque[float] = deque(maxlen=WINDOW)
        self.event_offcpu: deque[float] = deque(maxlen=WINDOW)
        self.event_runq: deque[float] = deque(maxlen=WINDOW)
        self.event_blocked: deque[float] = deque(maxlen=WINDOW)
        self._cpu_start = 0.0
        self._runq_start: float | None = None
        self._run_delay = ThreadRunDelay()
        self.service: defaultdict[str, deque[float]] = defaultdict(lambda: deque(maxlen=WINDOW))
        self._gc_start = 0.0

    def watch_gc(self) -> None:
        """Time the garbage collector's runs from now on (``close()`` stops it)."""
        if self._on_gc not in gc.callbacks:
            gc.callbacks.append(self._on_gc)

    def close(self) -> None:
        self._run_delay.close()
        if self._on_gc in gc.callbacks:
            gc.callbacks.remove(self._on_gc)

    def _on_gc(self, phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            self._gc_start = wall()
        else:
            self.service[f"gc/gen{info['generation']}"].append(wall() - self._gc_start)

    def _key(self, target_id: str, stamp: float) -> tuple[str, int]:
        return target_id, round(stamp / self._dt)

    def event_started(self) -> float:
        """The estimator thread starts an event: its wall time (and, kept, its CPU time
        and run delay). The run delay's ``os.pread`` releases the GIL, twice an event
        (py-spy: 18 % of the estimator thread's samples); reading it only in events
        that may publish made the lidar robot's in-node p99 worse in three alternating
        runs of three (62→67, 68→92, 44→50 ms, busy host), so every event reads it."""
        self._cpu_start = time.thread_time()
        self._runq_start = self._run_delay()
        return wall()

    def received(
        self,
        target_id: str,
        stamp: float,
        t: float,
        arrival: tuple[float, float] | None = None,
        real: float | None = None,
    ) -> None:
        """Queued for the estimator at ``t`` (``wall()``); ``arrival``: the driver's
        (arrival ``wall()``, publisher timestamp) if it has them
        (``drivers.detections.Arrival``): handoff = ``t`` − the arrival's wall time,
        transit = the real time now (``real``, default ``time.time()``) − handoff − the
        publisher's timestamp (both clocks advance alike over milliseconds)."""
        self._received.setdefault(self._key(target_id, stamp), t)
        if arrival is not None:
            callback_wall, published = arrival
            handoff = t - callback_wall
            self.handoff.append(handoff)
            if published == published:  # not NaN: the publisher stamped it
                now = time.time() if real is None else real
                self.transit.append(now - handoff - published)

    def dequeued(self, target_id: str, stamp: float, t: float) -> None:
        key = self._key(target_id, stamp)
        self._dequeued.setdefault(key, t)
        if key in self._received:
            self.queue.append(t - self._received[key])

    def published(self, target_id: str, stamp: float, t: float, event_start: float) -> None:
        key = self._key(target_id, stamp)
        dequeued = self._dequeued.pop(key, None)
        received = self._received.pop(key, None)
        if dequeued is not None:
            self.hold.append(t - dequeued)
            self.wait.append(max(0.0, event_start - dequeued))
            self.process.append(t - max(event_start, dequeued))
            cpu = time.thread_time() - self._cpu_start
            self.event_wall.append(t - event_start)
            self.event_cpu.append(cpu)
            offcpu = max(0.0, t - event_start - cpu)
            self.event_offcpu.append(offcpu)
            runq = self._run_delay()
            if runq is not None and self._runq_start is not None:
                self.event_runq.append(runq - self._runq_start)
                self.event_blocked.append(max(0.0, offcpu - (runq - self._runq_start)))
        if received is not None:
            self.total.append(t - received)

    def served(self, kind: str, seconds: float) -> None:
        self.service[kind].append(seconds)

    def forget_before(self, stamp: float) -> None:
        """Drop detections older than ``stamp`` that never got published (rejected)."""
        limit = round(stamp / self._dt)
        for table in (self._received, self._dequeued):
            for key in [k for k in table if k[1] < limit]:
                del table[key]

    def snapshot(self) -> dict[str, dict[str, float]]:
        out = {
            "transit": _summary(self.transit),
            "handoff": _summary(self.handoff),
            "queue": _summary(self.queue),
            "hold": _summary(self.hold),
            "total": _summary(self.total),
            "wait": _summary(self.wait),
            "process": _summary(self.process),
            "event_wall": _summary(self.event_wall),
            "event_cpu": _summary(self.event_cpu),
            "event_offcpu": _summary(self.event_offcpu),
            "event_runq": _summary(self.event_runq),
            "event_blocked": _summary(self.event_blocked),
        }
        for kind, samples in sorted(self.service.items()):
            out[f"service/{kind}"] = _summary(samples)
        return out

    def flat(self) -> dict[str, object]:
        """``snapshot()`` as one flat record (``queue/p99_ms`` ...) for a health entry."""
        return {
            f"{series}/{key}": value
            for series, summary in self.snapshot().items()
            for key, value in summary.items()
        }


def read_latency(log: str | Path, robot: str) -> dict[str, dict[str, float]]:
    """The last ``latency`` health record of ``robot`` in a run log, by series
    (``transit``, ``handoff``, ``queue``, ``hold``, ``total``, ``wait``, ``process``,
    ``event_wall``, ``event_cpu``, ``event_offcpu``, ``event_runq``, ``event_blocked``,
    ``service/<kind>``):
    ``n`` and p50/p99/max in ms (the inverse of ``LatencyProbe.flat``)."""
    from field.recorder import read_log

    last: dict[str, str] = {}
    for m in read_log(log, {f"/{robot}/diagnostics"}):
        for status in m.message.status:
            if status.name == f"{robot}/latency":
                last = {kv.key: kv.value for kv in status.values}
    out: dict[str, dict[str, float]] = {}
    for key, value in last.items():
        series, _, stat = key.rpartition("/")
        out.setdefault(series, {})[stat] = float(value)
    return out
