"""The robot node's event queue (field/node.py ``EventQueue``): detections and link
events overtake waiting device measurements; each class stays first in, first out."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from estimation.types import ImuSample, TargetDetection
from field.events import EventQueue, MeasurementEvent
from field.latency import run_delay
from field.links import LinkEvent, LinkEventKind


def _imu(i: int) -> MeasurementEvent:
    return MeasurementEvent("autopilot", i, ImuSample(float(i), np.zeros(3), np.zeros(3)))


def _det(i: int) -> MeasurementEvent:
    det = TargetDetection(float(i), "t1", np.zeros(2), np.eye(2))
    return MeasurementEvent("detections", i, det)


def test_detections_and_link_events_overtake_measurements_in_order() -> None:
    q = EventQueue()
    link = LinkEvent("husky2", LinkEventKind.PEER_ALIVE)
    events = [_imu(0), _imu(1), _det(0), _imu(2), link, _det(1)]
    for event in events:
        q.put(event)
    assert q.qsize() == 6
    got = [q.get(0.1) for _ in range(6)]
    expected = [events[i] for i in (2, 4, 5, 0, 1, 3)]
    assert all(a is b for a, b in zip(got, expected, strict=True))
    assert q.get(0.01) is None


def test_a_burst_of_detections_is_taken_at_once_and_nothing_else() -> None:
    q = EventQueue()
    link = LinkEvent("husky2", LinkEventKind.PEER_ALIVE)
    for event in (_imu(0), _det(0), _det(1), _det(2), _imu(1)):
        q.put(event)
    first = q.get(0.1)
    assert first is not None and first.value.stamp == 0.0
    rest = q.take_detections()
    assert [e.index for e in rest] == [1, 2]
    assert q.take_detections() == []  # the head is a measurement now
    q.put(link)
    assert q.take_detections() == []  # a link event is not a detection
    assert q.get(0.1) is link
    assert [q.get(0.1).index for _ in range(2)] == [0, 1]
    assert q.qsize() == 0 and q.get(0.01) is None


def test_latency_probe_splits_queue_and_hold() -> None:
    from field.latency import LatencyProbe

    probe = LatencyProbe(dt=0.5)
    probe.received("t1", 1.0, 10.000)
    probe.dequeued("t1", 1.0001, 10.004)  # same grid stamp
    probe.published("t1", 1.0, 10.010, 10.007)  # released by an event started at 10.007
    probe.received("t2", 1.5, 11.0)  # never published: forgotten, not counted
    probe.forget_before(2.0)
    snap = probe.snapshot()
    assert snap["queue"]["n"] == snap["hold"]["n"] == snap["total"]["n"] == 1
    assert abs(snap["queue"]["p50_ms"] - 4.0) < 1e-6
    assert abs(snap["hold"]["p50_ms"] - 6.0) < 1e-6
    assert abs(snap["total"]["p50_ms"] - 10.0) < 1e-6
    assert abs(snap["wait"]["p50_ms"] - 3.0) < 1e-6
    assert abs(snap["process"]["p50_ms"] - 3.0) < 1e-6
    assert probe.flat()["total/max_ms"] == snap["total"]["max_ms"]


def test_latency_probe_takes_the_drivers_arrival_timing() -> None:
    """A Zenoh driver's (callback wall, publisher timestamp) gives ``handoff`` (queued
    minus callback) and ``transit`` (real time at the queueing minus the handoff minus
    the publisher's timestamp); an unstamped sample (NaN) and a bridge's detection (no
    arrival) add no transit."""
    from drivers.detections import Arrival
    from field.latency import LatencyProbe

    probe = LatencyProbe(dt=0.5)
    probe.received("t1", 1.0, 10.004, Arrival(10.001, 1000.0), real=1000.005)
    probe.received("t2", 1.0, 10.005, Arrival(10.001, math.nan), real=1000.006)
    probe.received("t3", 1.0, 10.006)
    snap = probe.snapshot()
    assert snap["handoff"]["n"] == 2 and snap["transit"]["n"] == 1
    assert abs(snap["handoff"]["max_ms"] - 4.0) < 1e-6
    assert abs(snap["transit"]["p50_ms"] - 2.0) < 1e-6


def test_latency_summary_percentiles_and_max() -> None:
    from field.latency import LatencyProbe

    probe = LatencyProbe(dt=0.5)
    for ms in range(100, 0, -1):  # 100 .. 1 ms, unsorted on purpose
        probe.served("round", ms / 1000.0)
    s = probe.snapshot()["service/round"]
    assert s["n"] == 100
    assert abs(s["p50_ms"] - 50.5) < 1e-9
    assert abs(s["p99_ms"] - 99.01) < 1e-9
    assert abs(s["max_ms"] - 100.0) < 1e-9


def _compute(cpu_s: float) -> None:
    """Keep this thread's CPU busy for ``cpu_s`` seconds of its own CPU time."""
    import time

    end = time.thread_time() + cpu_s
    while time.thread_time() < end:
        pass


def _release(probe: Any, stamp: float, work: Callable[[], None]) -> None:
    """One detection through ``probe``: queued, taken, released by an event doing ``work``."""
    from field.latency import wall

    probe.received("t1", stamp, wall())
    probe.dequeued("t1", stamp, wall())
    start = probe.event_started()
    work()
    probe.published("t1", stamp, wall(), start)


def test_latency_probe_tells_computing_from_waiting() -> None:
    """A releasing event that sleeps shows wall time without CPU; one that computes both."""
    import time

    from field.latency import LatencyProbe

    probe = LatencyProbe(dt=0.5)
    _release(probe, 1.0, lambda: time.sleep(0.03))  # off a CPU: as when waiting for the GIL
    _release(probe, 1.5, lambda: _compute(0.03))
    walls, cpus, off = list(probe.event_wall), list(probe.event_cpu), list(probe.event_offcpu)
    assert all(w >= 0.03 for w in walls)
    assert cpus[0] < 0.01 and cpus[1] >= 0.03
    assert off[0] >= 0.02  # the sleep was off-CPU; the busy loop's share depends on load
    assert off == [max(0.0, w - c) for w, c in zip(walls, cpus, strict=True)]


@pytest.mark.skipif(run_delay() is None, reason="the kernel reports no run delay here")
def test_latency_probe_tells_waiting_for_a_cpu_from_being_blocked() -> None:
    """Off-CPU time splits into the run queue (a CPU-bound process on the same CPU took
    it) and blocked (a sleep, as for the GIL): both measured, not guessed."""
    import os
    import subprocess
    import sys
    import time

    from field.latency import LatencyProbe

    cpu = min(os.sched_getaffinity(0))
    probe = LatencyProbe(dt=0.5)
    hog = subprocess.Popen(
        [sys.executable, "-c", "import time\nend = time.time() + 3\nwhile time.time() < end: pass"],
        preexec_fn=lambda: os.sched_setaffinity(0, {cpu}),
    )
    before = os.sched_getaffinity(0)
    try:
        os.sched_setaffinity(0, {cpu})  # this thread shares the hog's CPU
        time.sleep(0.3)  # the hog is running
        _release(probe, 1.0, lambda: _compute(0.1))
        _release(probe, 1.5, lambda: time.sleep(0.05))
    finally:
        os.sched_setaffinity(0, before)
        hog.kill()
        hog.wait()
    runq, blocked = list(probe.event_runq), list(probe.event_blocked)
    assert runq[0] >= 0.02  # 100 ms of CPU beside a hog: the kernel shares the CPU
    assert blocked[1] >= 0.04 and runq[1] < blocked[1]  # a sleep is not a run queue wait
    off = list(probe.event_offcpu)
    assert blocked == [max(0.0, o - r) for o, r in zip(off, runq, strict=True)]


@pytest.mark.skipif(run_delay() is None, reason="the kernel reports no run delay here")
def test_thread_run_delay_reads_the_calling_threads_statistics() -> None:
    """The kept-open file follows the thread that asks (a fresh thread has waited far
    less than this test process's main thread)."""
    import threading

    from field.latency import ThreadRunDelay

    probe, results = ThreadRunDelay(), []

    def check() -> None:
        before = run_delay()
        mine = probe()
        after = run_delay()
        results.append(mine is not None and before is not None and after is not None
                       and before <= mine <= after)  # fmt: skip

    check()
    other = threading.Thread(target=check)
    other.start()
    other.join()
    check()
    probe.close()
    assert results == [True, True, True]
