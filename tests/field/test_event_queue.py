"""The robot node's event queue (field/node.py ``EventQueue``): detections and link
events overtake waiting device measurements; each class stays first in, first out."""

from __future__ import annotations

import numpy as np

from estimation.types import ImuSample, TargetDetection
from field.links import LinkEvent, LinkEventKind
from field.node import EventQueue, MeasurementEvent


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
