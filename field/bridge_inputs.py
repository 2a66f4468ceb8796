"""What a ROS bridge feeds into a robot run: ``cmd_vel``, detections, LIO-SAM's outputs.

The forwarders are called on the middleware's threads (the rclpy executor, rospy's
per-topic threads) and never block for long.

``InputForwarder`` makes a bridge input a device of the run, fed to ``RobotNode.inject``
so that ``field replay`` is exact: each payload is recorded raw through the run's raw
sink (``/<robot>/raw/<device>/<channel>``, stamped with the node clock at receipt, as a
driver's raw tap, ``drivers.raw``), then decoded by the device's decoder, and the value
is injected, which gives it the device's next index. Live and replay decode the same
bytes the same way. A payload the decoder refuses is recorded, counted as
``rejected: <reason>`` and not injected, exactly as the replay will count and skip it.
Used for LIO-SAM's outputs (device ``lio_sam``, the ROS 1 message bytes,
``bridge.ros1.lio_sam_outputs``) and, through ``DetectionForwarder``, for detections.

``DetectionForwarder`` makes a ROS ``detections`` topic a device of its own,
``ros2_detections`` or ``ros1_detections`` (``field.devices``): each detection the
bridge mapped (``bridge.detections``) is re-encoded with the stack's versioned detection
codec (``drivers.detections.encode``, robot = this robot) and those bytes are its raw
form on channel ``detections`` (the JSON, not the DDS CDR or TCPROS bytes of the ROS
message); ``field replay`` rebuilds the device with ``DetectionBus.from_recording``.
The detection keeps its ``header.stamp``; one whose stamp is more than
``max_stamp_offset_s`` from the robot's clock at receipt is not on that clock (e.g. wall
time in an emulated run): it is counted as ``rejected: stamp not on the robot clock`` and
neither recorded nor injected (it would be dropped as late, or held forever).
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable
from typing import Any

from drivers.detections import decode, encode
from drivers.raw import DETECTIONS_CHANNEL, RawSink
from estimation.types import TargetDetection

#: a detection stamped further than this (s) from the robot's clock at receipt is refused
MAX_STAMP_OFFSET_S = 5.0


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
Inject = Callable[[str, Any], int]
#: ``decode(channel, payload)``: the device's value, or a ``ValueError`` (``reason`` if any)
Decode = Callable[[str, bytes], Any]


def _reason(err: ValueError) -> str:
    return str(getattr(err, "reason", "") or err)


class InputForwarder:
    """Payloads from a bridge -> raw log -> ``decode`` -> the node's queue, as ``device``.

    Until ``attach`` (the node is built after the bridge) and after ``close`` (the node
    is stopping), payloads are counted as ignored (``ignored: not attached`` /
    ``ignored: closed``) and neither recorded nor injected.
    """

    def __init__(self, device: str, decode: Decode) -> None:
        self.device = device
        self._decode = decode
        self._lock = threading.Lock()
        self._inject: Inject | None = None
        self._clock: Callable[[], float] | None = None
        self._raw_sink: RawSink | None = None
        self._closed = False
        self.counts: Counter[str] = Counter()
        #: how far (s) a value's own stamp may be from the clock at receipt (``forward``)
        self.max_stamp_offset_s = MAX_STAMP_OFFSET_S

    def attach(self, inject: Inject, clock: Callable[[], float], raw_sink: RawSink | None) -> None:
        """Start forwarding to ``inject``; ``raw_sink`` is ``None`` when raw is not recorded."""
        with self._lock:
            self._inject, self._clock, self._raw_sink = inject, clock, raw_sink

    def forward(self, channel: str, payload: bytes, stamp: float | None = None) -> None:
        """Record, decode and inject one payload; ``stamp``, when given, is the value's own
        stamp, which must be on the robot's clock (within ``max_stamp_offset_s``)."""
        # one lock around record + inject: the raw frames and the indices stay in one order
        with self._lock:
            if self._closed:  # the node is stopping
                self.counts["ignored: closed"] += 1
                return
            if self._inject is None or self._clock is None:
                self.counts["ignored: not attached"] += 1
                return
            now = self._clock()
            if stamp is not None and not abs(stamp - now) <= self.max_stamp_offset_s:
                self.counts["rejected: stamp not on the robot clock"] += 1
                return
            if self._raw_sink is not None:
                self._raw_sink(channel, now, payload)
            try:
                value = self._decode(channel, payload)
            except ValueError as err:
                self.counts[f"rejected: {_reason(err)}"] += 1
                return
            self._inject(self.device, value)
            self.counts["injected"] += 1

    def close(self) -> None:
        with self._lock:
            self._closed = True


class DetectionForwarder(InputForwarder):
    """Bridge detections -> the stack's detection JSON -> raw log + the node's queue."""

    def __init__(
        self, robot_id: str, device: str, max_stamp_offset_s: float = MAX_STAMP_OFFSET_S
    ) -> None:
        super().__init__(device, self._decode_detection)
        self.robot_id = robot_id
        self.max_stamp_offset_s = max_stamp_offset_s

    @staticmethod
    def _decode_detection(channel: str, payload: bytes) -> TargetDetection:
        return decode(payload)[1]

    def __call__(self, detection: TargetDetection) -> None:
        """One mapped detection (called on the bridge's thread)."""
        self.forward(DETECTIONS_CHANNEL, encode(self.robot_id, detection), detection.stamp)
