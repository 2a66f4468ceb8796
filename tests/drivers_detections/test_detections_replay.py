"""DetectionBus raw tap and exact replay (drivers.raw) over real loopback Zenoh sessions.

The detector emulator (with a seeded FaultInjector) and a raw publisher of malformed
payloads share one listening session; the driver connects with its own session and
records what it decodes. Replay gives the same detections and counters.
"""

from __future__ import annotations

import numpy as np
import pytest
import zenoh

from drivers.detections import DetectionBus
from drivers.raw import RawFrame, RecordingError
from drivers.zenoh_config import zenoh_config
from sim_hw.detector import ZenohDetector
from sim_hw.faults import FaultInjector, PacketFaults
from sim_hw.geometry import Scene
from sim_hw.runner import free_port
from sim_hw.sensors import RelativePositionNoise
from sim_hw.world import RobotSetup, TargetSetup, World

BAD = [b"not json", b'{"version":9}', b"\xff\xfe"]


def fields(d: object) -> tuple:
    return (d.stamp, d.target_id, np.asarray(d.relative_position).tobytes(),  # type: ignore[attr-defined]
            np.asarray(d.covariance).tobytes())  # type: ignore[attr-defined]  # fmt: skip


def test_replay_reproduces_live_exactly() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    world = World(Scene(), [RobotSetup("husky1", 2.0, 1.0)],
                  [TargetSetup("t1", (0.0, 0.0, 0.0, 0.0))], process_noise=0.0)  # fmt: skip
    noise = RelativePositionNoise(np.diag([1e-4, 4e-4]), range_m=10.0)
    faults = FaultInjector(PacketFaults(corrupt=0.3, truncate=0.2), seed=2)
    frames: list[RawFrame] = []
    live = []
    with zenoh.open(zenoh_config(listen=[endpoint])) as session:
        detector = ZenohDetector(session, world, "husky1", noise=noise, rate_hz=10.0,
                                 seed=5, faults=faults)  # fmt: skip
        raw = session.declare_publisher("fleet/husky1/detections")
        url = f"zenoh:fleet/husky1/detections?connect={endpoint}"
        with DetectionBus(url, clock=world.now, robot_id="husky1",
                          raw_sink=lambda ch, t, d: frames.append(RawFrame(ch, t, d))) as bus:
            assert bus.recv(timeout=0.5) is None  # the route is up once the session opened
            for k in range(30):
                world.step(0.1 * k)
                detector.step(0.1 * k)
                if k % 10 == 5:
                    for payload in BAD:
                        raw.put(payload)
            while (det := bus.recv(timeout=1.0)) is not None:
                live.append(det)
            live_rejected, live_delivered = dict(bus.rejected), bus.counts["delivered"]
            live_last = bus.last_delivery
        raw.undeclare()
        detector.close()
    assert faults.counts["corrupted"] > 3 and live_rejected["malformed"] >= 3
    assert len(frames) == 30 + 9 and live_delivered == len(live) > 5
    replay = DetectionBus.from_recording(frames, robot_id="husky1")
    replayed = list(iter(lambda: replay.recv(1.0), None))
    assert replay.at_end and replay.last_delivery == live_last is not None
    assert [fields(d) for d in replayed] == [fields(d) for d in live]
    assert dict(replay.rejected) == live_rejected
    replay.close()
    with pytest.raises(RecordingError):
        DetectionBus.from_recording([RawFrame("data", 0.0, b"{}")])
