"""Emulated target detector: eq. 9 detections published on Zenoh.

Every ``1 / rate_hz`` seconds of sim time the detector of robot ``i`` measures each
target within range (``sim_hw.sensors.RelativePositionNoise``) and publishes one
message per detection on ``fleet/<robot>/detections`` (DESIGN.md section 6).

Wire format, version 1 (the contract ``drivers.detections`` decodes; encoded here
independently with plain ``json`` so that driver and emulator check each other):
a UTF-8 JSON object

    {"version": 1, "robot": "husky1", "target_id": "t1", "stamp": 12.5,
     "relative_position": [dx, dy], "covariance": [[r11, r12], [r21, r22]]}

with stamp in sim seconds, position in metres (robot minus target, world-aligned
frame) and covariance in m^2. A ``FaultInjector`` may drop, corrupt or truncate
messages; fault delays are not modelled here (Zenoh delivers in order).

``latency_s`` models the detector's processing time (a camera frame through a
detector takes tens of ms on a robot): a detection stamped t is published at sim time
t + latency_s. The default 0 is the worst case for the robot: the detection arrives
before the robot's own odometry/IMU for its instant, and SLAM must wait for them.
"""

from __future__ import annotations

import json
from collections.abc import Callable

import numpy as np

from sim_hw.faults import FaultInjector
from sim_hw.interfaces import WorldView
from sim_hw.sensors import RelativePositionNoise

WIRE_VERSION = 1


def detections_key(robot_id: str) -> str:
    return f"fleet/{robot_id}/detections"


class DetectorEmulator:
    """Publishes the detections of one robot; ``step(now)`` emits what is due."""

    def __init__(
        self,
        world: WorldView,
        robot_id: str,
        publish: Callable[[bytes], None],
        noise: RelativePositionNoise,
        rate_hz: float = 2.0,
        seed: int = 0,
        faults: FaultInjector | None = None,
        latency_s: float = 0.0,
    ) -> None:
        if rate_hz <= 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        if not latency_s >= 0:
            raise ValueError(f"latency_s must be >= 0, got {latency_s}")
        self.world = world
        self.robot_id = robot_id
        self.noise = noise
        self.period = 1.0 / rate_hz
        self._publish = publish
        self._rng = np.random.default_rng(seed)
        self._faults = faults
        self._next = 0.0
        self.latency_s = latency_s
        self._processing: list[tuple[float, bytes]] = []  # (publish at, payload)
        self.sent = 0

    def step(self, now: float) -> None:
        while self._next <= now + 1e-9:
            self._emit()
            self._next += self.period
        while self._processing and self._processing[0][0] <= now + 1e-9:
            self._publish(self._processing.pop(0)[1])
            self.sent += 1

    def _emit(self) -> None:
        """Detections stamped with the world's time (the step that made them due)."""
        truth = self.world.robot_truth(self.robot_id)
        for tid, z in self.noise.measure(truth.position, self.world.target_states(), self._rng):
            payload = encode(self.robot_id, tid, truth.stamp, z, self.noise.R)
            if self._faults is not None:
                fate = self._faults.apply(payload)
                if fate is None:
                    continue
                payload = fate[0]
            self._processing.append((truth.stamp + self.latency_s, payload))


def encode(robot_id: str, target_id: str, stamp: float, z: np.ndarray, R: np.ndarray) -> bytes:
    """Version-1 wire bytes of one detection (see the module docstring)."""
    message = {
        "version": WIRE_VERSION,
        "robot": robot_id,
        "target_id": target_id,
        "stamp": float(stamp),
        "relative_position": [float(z[0]), float(z[1])],
        "covariance": [[float(R[0, 0]), float(R[0, 1])], [float(R[1, 0]), float(R[1, 1])]],
    }
    return json.dumps(message, separators=(",", ":")).encode()


class ZenohDetector:
    """A ``DetectorEmulator`` publishing through a publisher declared on ``session``."""

    def __init__(self, session: object, world: WorldView, robot_id: str, **kwargs: object) -> None:
        import zenoh

        self.key = detections_key(robot_id)
        self._pub = session.declare_publisher(  # type: ignore[attr-defined]
            self.key, congestion_control=zenoh.CongestionControl.BLOCK
        )
        self.emulator = DetectorEmulator(world, robot_id, self._pub.put, **kwargs)  # type: ignore[arg-type]

    def step(self, now: float) -> None:
        self.emulator.step(now)

    def close(self) -> None:
        self._pub.undeclare()
