"""What a ROS bridge feeds into a robot run: ``cmd_vel`` and detections (field/bridges.py).

Both forwarders are called on the bridge's thread (the rclpy executor) and never block.

``DetectionForwarder`` makes the ROS 2 ``detections`` topic a device of its own,
``ros2_detections`` (``field.devices.ROS2_DETECTIONS``), so that ``field replay`` is exact:

1. each valid detection the bridge decoded (``bridge.ros2.messages.detection_from_odometry``)
   is re-encoded with the stack's versioned detection codec (``drivers.detections.encode``,
   robot = this robot) and those bytes are its raw form: recorded through the run's raw
   sink on channel ``detections``, stamped with the node clock (``drivers.raw``). The
   raw form of this device is that JSON, not the DDS CDR bytes of the ROS message;
2. the bytes are decoded again (``drivers.detections.decode``) and the decoded detection
   is handed to ``RobotNode.inject``, which gives it the device's next index. Live and
   replay therefore decode the same bytes the same way: ``field replay`` rebuilds the
   device with ``DetectionBus.from_recording`` (``field.devices.replay_device``).

A detection the codec refuses (it is stricter than the ROS mapping, e.g. a covariance
asymmetric by more than 1e-12) is recorded, counted as ``rejected: <reason>`` and not
injected, exactly as the replayed driver will count and skip it.
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable
from typing import Any

from drivers.detections import DetectionDecodeError, decode, encode
from drivers.raw import DETECTIONS_CHANNEL, RawSink
from estimation.types import TargetDetection


class CommandForwarder:
    """``cmd_vel`` (v, omega) from a bridge to the base driver, until ``close``.

    Called on the bridge's thread; failures of the driver are counted by type."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._base: Any = None
        self._closed = False
        self.counts: Counter[str] = Counter()

    def attach(self, base: Any) -> None:
        with self._lock:
            self._base = base

    def __call__(self, v: float, omega: float) -> None:
        with self._lock:
            if self._closed or self._base is None:
                self.counts["ignored: no base attached"] += 1
                return
            try:
                self._base.command_velocity(v, omega)
            except Exception as exc:  # e.g. HuskyBusError: counted, shown in diagnostics
                self.counts[f"failed: {type(exc).__name__}"] += 1
                return
            self.counts["forwarded"] += 1

    def close(self) -> None:
        """No more commands; a base that was commanded is stopped (once)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            if self._base is not None and self.counts["forwarded"]:
                try:
                    self._base.stop()
                except Exception as exc:  # the base may be gone already
                    self.counts[f"stop failed: {type(exc).__name__}"] += 1


#: ``inject(device, value)`` of the robot node (``RobotNode.inject``)
Inject = Callable[[str, TargetDetection], int]


class DetectionForwarder:
    """ROS 2 detections -> raw log + the node's event queue as device ``device``.

    Until ``attach`` (the node is built after the bridge) and after ``close``,
    detections are counted as ignored and neither recorded nor injected.
    """

    def __init__(self, robot_id: str, device: str) -> None:
        self.robot_id = robot_id
        self.device = device
        self._lock = threading.Lock()
        self._inject: Inject | None = None
        self._clock: Callable[[], float] | None = None
        self._raw_sink: RawSink | None = None
        self._closed = False
        self.counts: Counter[str] = Counter()

    def attach(self, inject: Inject, clock: Callable[[], float], raw_sink: RawSink | None) -> None:
        """Start forwarding to ``inject``; ``raw_sink`` is ``None`` when raw is not recorded."""
        with self._lock:
            self._inject, self._clock, self._raw_sink = inject, clock, raw_sink

    def __call__(self, detection: TargetDetection) -> None:
        # one lock around record + inject: the raw frames and the indices stay in one order
        with self._lock:
            if self._closed or self._inject is None or self._clock is None:
                self.counts["ignored: not attached"] += 1
                return
            payload = encode(self.robot_id, detection)
            if self._raw_sink is not None:
                self._raw_sink(DETECTIONS_CHANNEL, self._clock(), payload)
            try:
                _, decoded = decode(payload)
            except DetectionDecodeError as err:
                self.counts[f"rejected: {err.reason}"] += 1
                return
            self._inject(self.device, decoded)
            self.counts["injected"] += 1

    def close(self) -> None:
        with self._lock:
            self._closed = True
