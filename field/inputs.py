"""The robot node's inputs: device drivers and bridges into the node's event queue.

Every measurement enters the queue as a ``MeasurementEvent`` carrying its device's
running index, which the journal records and ``field replay`` feeds back. A driver's
measurements get there one of two ways:

- **a reader thread** per device: ``recv`` → the queue. Backpressure policy: IMU, CAN
  and GPS values are never dropped (the queue is unbounded for them; a backlog shows in
  the node's ``health()['queue']``); a lidar scan is skipped, and counted
  (``scans_skipped``), when ``max_pending_scans`` (4 = 0.4 s at 10 Hz, more than the
  estimator's bursts of work) scans are already waiting. A value that is not a
  measurement (a device status) goes to ``Outputs.device_status``. With
  ``runtime.device_process`` (opt-in) the base, autopilot and lidar drivers are
  ``field.device_host.HostedDriver``: their reader here only takes the decoded values
  (and logs the raw frames) the device process relays;
- **pulled by the estimator thread**, for a driver that announces its arrivals (it has
  an ``on_arrival`` attribute: the Zenoh detections driver, ``drivers.detections``).
  Its receiving thread queues the bytes in the driver and then puts a ``DeviceReady`` in
  the node's queue; the estimator thread, on that event, drains the driver with
  ``recv(0)`` (``pull``) and processes what it got as one batch. A detection thus
  reaches the estimator with one thread wake-up fewer than through a reader thread
  (issue 5: that hop was the ``handoff`` of benchmarks/field.py, p99 2-21 ms on 2
  shared cores). The driver decodes and records the raw bytes on the estimator
  thread, as a reader would.

Bridges (``field.bridge_inputs``) ``inject`` their measurements from their own threads.
The latency probe (``field.latency``) notes each detection as it is queued; a pulled
one as queued by its receiving thread.
"""

from __future__ import annotations

import functools
import threading
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

from estimation.types import GpsFix, ImuSample, LidarScan, TargetDetection, WheelOdometry
from field.devices import Driver, prepare_device
from field.events import DeviceReady, EventQueue, MeasurementEvent
from field.latency import LatencyProbe, wall
from field.outputs import Outputs

MEASUREMENTS = (WheelOdometry, ImuSample, GpsFix, LidarScan, TargetDetection)


def announces(driver: Driver) -> bool:
    """True for a driver the estimator pulls (module docstring): it has ``on_arrival``."""
    return hasattr(driver, "on_arrival")


class NodeInputs:
    """The node's drivers and bridge inputs, feeding ``events`` (module docstring).

    ``counts`` is the node's counter (``scans_skipped`` goes there). Thread-safe:
    readers, bridges and the estimator thread all call in.
    """

    def __init__(
        self,
        drivers: dict[str, Driver],
        events: EventQueue,
        outputs: Outputs,
        latency: LatencyProbe,
        counts: Counter[str],
        stopped: threading.Event,
        max_pending_scans: int = 4,
    ) -> None:
        self.drivers = drivers
        self.events = events
        self.outputs = outputs
        self.latency = latency
        self.counts = counts
        self.max_pending_scans = max_pending_scans
        self._stopped = stopped
        self._lock = threading.Lock()
        self._pending_scans = 0
        self._index: Counter[str] = Counter()  # each device's next measurement index

    def start(self) -> list[tuple[str, Callable[[], None]]]:
        """Hook up the announcing drivers; the reader threads to run, as (name, target)."""
        readers: list[tuple[str, Callable[[], None]]] = []
        for name, driver in self.drivers.items():
            if announces(driver):
                driver.on_arrival = functools.partial(  # type: ignore[attr-defined]
                    self.events.put, DeviceReady(name)
                )
            else:
                readers.append((f"{name}-reader", functools.partial(self._read, name, driver)))
        return readers

    @property
    def pending_scans(self) -> int:
        with self._lock:
            return self._pending_scans

    def scan_taken(self) -> None:
        """The estimator took a lidar scan off the queue (it no longer counts as waiting)."""
        with self._lock:
            self._pending_scans -= 1

    def inject(self, device: str, value: Any) -> int:
        """Queue ``value`` as the next measurement of a bridge-fed ``device`` (any thread;
        e.g. ``ros2_detections``, ``field.bridge_inputs``), journalled like a driver's
        (``field replay`` needs ``device``'s raw recording); its index."""
        if device in self.drivers:
            raise ValueError(f"{device!r} is a driver of this node; inject another name")
        index = self._next_index(device)
        self._put(MeasurementEvent(device, index, value))
        return index

    def pull(self, device: str) -> list[MeasurementEvent]:
        """Everything an announcing ``device`` has waiting now, in order (estimator
        thread; ``DeviceReady``). Empty when an earlier pull took it already."""
        driver = self.drivers[device]
        out = []
        while (value := driver.recv(0)) is not None:
            if not isinstance(value, MEASUREMENTS):
                self.outputs.device_status(device, value)
                continue
            event = MeasurementEvent(device, self._next_index(device), value)
            self._note(event, pulled=True)
            out.append(event)
        return out

    def _next_index(self, device: str) -> int:
        with self._lock:
            index = self._index[device]
            self._index[device] += 1
            return index

    def _read(self, name: str, driver: Driver) -> None:
        prepare_device(name, driver, self._stopped.is_set)
        while not self._stopped.is_set():
            value = driver.recv(0.2)
            if value is None:
                continue
            if not isinstance(value, MEASUREMENTS):
                self.outputs.device_status(name, value)
                continue
            index = self._next_index(name)  # a skipped scan keeps its index (replay)
            if isinstance(value, LidarScan):
                with self._lock:
                    if self._pending_scans >= self.max_pending_scans:
                        self.counts["scans_skipped"] += 1
                        continue
                    self._pending_scans += 1
            self._put(MeasurementEvent(name, index, value))

    def _put(self, event: MeasurementEvent) -> None:
        self._note(event)
        self.events.put(event)

    def _note(self, event: MeasurementEvent, *, pulled: bool = False) -> None:
        """A detection queued for the estimator, for the latency probe, with the driver's
        timing. A pulled one counts as queued by its receiving thread (``handoff`` 0: no
        thread hands it over; its wait for the estimator thread is the probe's ``queue``)."""
        if not isinstance(event.value, TargetDetection):
            return
        det = event.value
        arrival = getattr(self.drivers.get(event.device), "last_arrival", None)
        if not (pulled and arrival is not None):
            self.latency.received(det.target_id, det.stamp, wall(), arrival)
            return
        since_callback = wall() - arrival.wall  # the real time then, for the transit
        real = time.time() - since_callback
        self.latency.received(det.target_id, det.stamp, arrival.wall, arrival, real=real)
