"""The node's inputs (field/inputs.py): the Zenoh detections driver has no reader
thread; its callback wakes the estimator's queue, which pulls the detections itself.

Real Zenoh sessions on loopback: a publisher session and the driver's own.
"""

from __future__ import annotations

import threading
import time
from collections import Counter

import numpy as np
import pytest
import zenoh

from drivers.detections import DetectionBus, encode
from drivers.zenoh_config import zenoh_config
from estimation.types import TargetDetection
from field.events import DeviceReady, EventQueue, MeasurementEvent
from field.inputs import NodeInputs, announces
from field.latency import LatencyProbe, wall
from sim_hw.runner import free_port


class _Outputs:
    """What the inputs hand device statuses to (the node's ``Outputs``)."""

    def __init__(self) -> None:
        self.statuses: list[tuple[str, object]] = []

    def device_status(self, device: str, value: object) -> None:
        self.statuses.append((device, value))


def _detection(stamp: float, target: str) -> TargetDetection:
    return TargetDetection.create(stamp, target, [1.0, 2.0], np.eye(2) * 0.1)


@pytest.fixture
def bus_and_publisher():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus = DetectionBus(
        f"zenoh:fleet/husky1/detections?listen={endpoint}",
        clock=lambda: 0.0,
        robot_id="husky1",
        wall=wall,
    )
    session = zenoh.open(zenoh_config(connect=[endpoint]))
    publisher = session.declare_publisher("fleet/husky1/detections")
    deadline = time.monotonic() + 10.0
    while not publisher.matching_status.matching and time.monotonic() < deadline:
        time.sleep(0.02)
    yield bus, publisher
    publisher.undeclare()
    session.close()
    bus.close()


def _events(queue: EventQueue, n: int, timeout: float = 5.0) -> list[object]:
    out = []
    deadline = time.monotonic() + timeout
    while len(out) < n and time.monotonic() < deadline:
        event = queue.get(0.05)
        if event is not None:
            out.append(event)
    return out


def test_detections_are_pulled_on_the_callbacks_wakeup_not_read_by_a_thread(
    bus_and_publisher,
) -> None:
    bus, publisher = bus_and_publisher
    events, probe = EventQueue(), LatencyProbe(dt=0.5)
    inputs = NodeInputs(
        {"detections": bus}, events, _Outputs(), probe, Counter(), threading.Event()
    )
    assert announces(bus)
    assert inputs.start() == []  # no reader thread for it
    for target in ("t1", "t2", "t3"):
        publisher.put(encode("husky1", _detection(1.0, target)))
    publisher.put(b"not json")  # rejected by the driver: a wake-up that pulls nothing
    wakeups = _events(events, 4)
    assert wakeups == [DeviceReady("detections")] * 4
    pulled = inputs.pull("detections")
    assert [e.index for e in pulled] == [0, 1, 2]
    assert all(isinstance(e, MeasurementEvent) and e.device == "detections" for e in pulled)
    assert [e.value.target_id for e in pulled] == ["t1", "t2", "t3"]
    assert inputs.pull("detections") == []  # the later wake-ups find it drained
    publisher.put(encode("husky1", _detection(1.5, "t1")))
    assert _events(events, 1) == [DeviceReady("detections")]
    assert [e.index for e in inputs.pull("detections")] == [3]  # the index runs on
    health = bus.health()
    assert health["delivered"] == 4 and health["rejected"] == {"malformed": 1}
    # a pulled detection counts as queued at its callback: no handoff, the transit kept
    snap = probe.snapshot()
    assert snap["handoff"]["n"] == 4 and snap["handoff"]["max_ms"] == 0.0
    assert snap["transit"]["n"] == 4 and 0.0 <= snap["transit"]["max_ms"] < 1000.0


def test_an_arrival_callback_that_fails_is_kept_in_health_and_the_payload_kept(
    bus_and_publisher,
) -> None:
    bus, publisher = bus_and_publisher

    def broken() -> None:
        raise RuntimeError("queue gone")

    bus.on_arrival = broken
    publisher.put(encode("husky1", _detection(1.0, "t1")))
    deadline = time.monotonic() + 5.0
    while not bus.health().get("arrival_callback_errors") and time.monotonic() < deadline:
        time.sleep(0.02)
    health = bus.health()
    assert health["arrival_callback_errors"] == 1
    assert "queue gone" in health["last_arrival_error"]
    detection = bus.recv(0)
    assert detection is not None and detection.target_id == "t1"


def test_injected_measurements_get_running_indices_and_not_a_drivers_name() -> None:
    events = EventQueue()
    inputs = NodeInputs({}, events, _Outputs(), LatencyProbe(dt=0.5), Counter(), threading.Event())
    assert [inputs.inject("ros2_detections", _detection(1.0, t)) for t in ("a", "b")] == [0, 1]
    assert [e.index for e in _events(events, 2)] == [0, 1]
    inputs.drivers["detections"] = object()  # type: ignore[assignment]
    with pytest.raises(ValueError, match="is a driver of this node"):
        inputs.inject("detections", _detection(1.0, "a"))
