"""The robot node's events and its queue (``field.node``).

A ``MeasurementEvent`` is one device measurement as a reader delivered it; link
events (frames, liveliness) come from ``field.links``; a ``JobOutcomeEvent`` is a
SLAM job's outcome from the worker process; a ``DeviceReady`` says a driver without a
reader thread has a detection to pull. The queue is first in, first out, except that
detections, link events, job outcomes and ``DeviceReady`` go ahead of waiting
measurements.
"""

from __future__ import annotations

import heapq
import itertools
import threading
from dataclasses import dataclass
from typing import Any

from estimation.types import TargetDetection
from field.links import LinkEvent


@dataclass(frozen=True)
class MeasurementEvent:
    device: str
    index: int  #: the how-many-th measurement this device delivered (0-based)
    value: Any


@dataclass(frozen=True)
class JobOutcomeEvent:
    """A deferred SLAM job's outcome, back from the worker (``field.slam_worker``)."""

    outcome: Any


@dataclass(frozen=True)
class DeviceReady:
    """A driver that announces its arrivals (``field.inputs``) has a measurement waiting;
    the estimator thread drains it (one per arrival, so some find it drained already)."""

    device: str


Event = MeasurementEvent | LinkEvent | JobOutcomeEvent | DeviceReady


def is_detection(event: object) -> bool:
    return isinstance(event, MeasurementEvent) and isinstance(event.value, TargetDetection)


class EventQueue:
    """The node's event queue: first in, first out, except that detections, link events
    and job outcomes go ahead of waiting device measurements (the order the estimator
    consumed is journalled, so replay does not depend on it). Thread-safe; ``put`` never
    blocks. ``take_detections`` hands over a burst of detections at once (one batch)."""

    def __init__(self) -> None:
        self._heap: list[tuple[int, int, Event]] = []
        self._seq = itertools.count()
        self._ready = threading.Condition()

    def put(self, event: Event) -> None:
        urgent = not isinstance(event, MeasurementEvent) or is_detection(event)
        with self._ready:
            heapq.heappush(self._heap, (int(not urgent), next(self._seq), event))
            self._ready.notify()

    def get(self, timeout: float) -> Event | None:
        with self._ready:
            if not self._heap and not self._ready.wait_for(lambda: bool(self._heap), timeout):
                return None
            return heapq.heappop(self._heap)[2]

    def take_detections(self) -> list[MeasurementEvent]:
        """The detections at the head of the queue now, in order, without waiting."""
        out: list[MeasurementEvent] = []
        with self._ready:
            while self._heap and is_detection(self._heap[0][2]):
                event = heapq.heappop(self._heap)[2]
                assert isinstance(event, MeasurementEvent)
                out.append(event)
        return out

    def qsize(self) -> int:
        with self._ready:
            return len(self._heap)
