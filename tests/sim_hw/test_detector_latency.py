"""The emulated detector's processing latency (sim_hw/detector.py ``latency_s``)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sim_hw.detector import DetectorEmulator
from sim_hw.geometry import Scene
from sim_hw.sensors import RelativePositionNoise
from sim_hw.world import RobotSetup, TargetSetup, World


def _run(latency_s: float) -> list[tuple[float, float]]:
    world = World(
        Scene(), [RobotSetup("r1", 0.0, 0.0)], [TargetSetup("t1", (3.0, 0.0, 1.0, 0.0))], seed=1
    )
    sent: list[tuple[float, float]] = []  # (publish time, stamp)
    now = [0.0]
    noise = RelativePositionNoise(0.09 * np.eye(2), 50.0)
    det = DetectorEmulator(
        world, "r1", lambda b: sent.append((now[0], json.loads(b)["stamp"])), noise,
        rate_hz=2.0, latency_s=latency_s,
    )  # fmt: skip
    for k in range(1, 401):  # 2 s at the runner's 5 ms tick
        now[0] = k * 0.005
        world.step(now[0])
        det.step(now[0])
    return sent


def test_detections_are_published_latency_after_their_stamp() -> None:
    for latency in (0.0, 0.05):
        sent = _run(latency)
        assert len(sent) == (5 if latency == 0 else 4)  # stamp 2.0 is out at 2.0 + latency
        for published, stamp in sent:
            assert published == pytest.approx(stamp + latency, abs=1e-9)


def test_negative_latency_is_refused() -> None:
    with pytest.raises(ValueError, match="latency_s"):
        DetectorEmulator(None, "r1", print, RelativePositionNoise(np.eye(2), 1.0), latency_s=-1)  # type: ignore[arg-type]
