"""LIO-SAM's outputs as measurements of device ``lio_sam``, live and in replay (no ROS).

What ``LioSamEngine`` consumes from LIO-SAM (ros-zenoh-integration.md §2.1) arrives as
ROS 1 message bytes (``ros1_wire``) on two channels:

- ``odometry``: ``lio_sam/mapping/odometry`` -> ``LioSamOdometry`` (the mapped pose);
- ``path``: ``lio_sam/mapping/path`` -> ``LioSamPath`` (every keyframe pose so far).

For exact replay these are inputs like any device's: in a robot run each message's bytes
are recorded raw (``/<robot>/raw/lio_sam/<channel>``), decoded by ``decode_output`` and
injected into the node's queue (``field.bridge_inputs.InputForwarder``), so the engine
applies them on the estimator thread in journal order; ``field replay`` decodes the same
bytes with ``LioSamRecording``. A message that does not decode or carries non-finite or
unnormalisable values raises ``LioSamOutputError`` and is counted and skipped, live and
in replay alike. ``PendingOutputs`` is for use without a robot node (tests, tools).
"""

from __future__ import annotations

import queue
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from bridge.ros1.ros1_wire import Ros1WireError, decode_odometry, decode_path
from drivers.raw import Recording
from estimation.types import FloatArray

LIO_SAM_DEVICE = "lio_sam"
ODOMETRY_CHANNEL = "odometry"
PATH_CHANNEL = "path"


class LioSamOutputError(ValueError):
    """A LIO-SAM message that cannot be used; ``reason`` names the counter."""

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        super().__init__(f"{reason}: {detail}")


@dataclass(frozen=True, eq=False)
class LioSamOdometry:
    """One ``lio_sam/mapping/odometry`` message: LIO-SAM's mapped pose at a scan stamp."""

    stamp: float
    position: FloatArray  # (3,) in LIO-SAM's map frame (the stack's ENU world)
    orientation_xyzw: FloatArray  # (4,) unit quaternion


@dataclass(frozen=True, eq=False)
class LioSamPath:
    """One ``lio_sam/mapping/path`` message: all keyframe poses (corrected) so far."""

    stamp: float  # header stamp: the scan that produced this path
    keyframe_stamps: FloatArray  # (n,) non-decreasing
    positions: FloatArray  # (n, 3)
    orientations_xyzw: FloatArray  # (n, 4) unit quaternions


LIO_SAM_OUTPUTS = (LioSamOdometry, LioSamPath)


def _unit(q: FloatArray, what: str) -> FloatArray:
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(norm < 1e-6):
        raise LioSamOutputError("bad_orientation", f"{what}: zero quaternion")
    return np.asarray(q / norm, dtype=np.float64)


def _finite(what: str, *arrays: Any) -> None:
    if not all(np.all(np.isfinite(a)) for a in arrays):
        raise LioSamOutputError("not_finite", f"{what} has non-finite values")


def decode_output(channel: str, data: bytes) -> LioSamOdometry | LioSamPath:
    """The value of one LIO-SAM message (module docstring); ``LioSamOutputError`` if none."""
    try:
        if channel == ODOMETRY_CHANNEL:
            odom = decode_odometry(data)
            _finite("odometry", odom.position, odom.orientation_xyzw)
            return LioSamOdometry(
                odom.header.stamp, odom.position, _unit(odom.orientation_xyzw, "odometry")
            )
        if channel == PATH_CHANNEL:
            path = decode_path(data)
            stamps = np.array([p.header.stamp for p in path.poses], dtype=np.float64)
            positions = np.array([p.position for p in path.poses], dtype=np.float64)
            quats = np.array([p.orientation_xyzw for p in path.poses], dtype=np.float64)
            _finite("path", positions, quats)
            if np.any(np.diff(stamps) < 0.0):
                raise LioSamOutputError("keyframes_out_of_order", "path stamps decrease")
            return LioSamPath(
                path.header.stamp, stamps, positions.reshape(-1, 3),
                _unit(quats.reshape(-1, 4), "path"),
            )  # fmt: skip
    except Ros1WireError as err:
        raise LioSamOutputError(err.reason, str(err)) from None
    raise LioSamOutputError("unknown_channel", f"{channel!r} is not a LIO-SAM output")


class LioSamRecording:
    """Replay of device ``lio_sam``: the recorded ``(channel, stamp, bytes)`` frames,
    decoded in order (shaped like a driver: ``recv``, ``close``, ``health``)."""

    def __init__(self, frames: Iterable[tuple[str, float, bytes]]) -> None:
        self._recording = Recording(frames, [ODOMETRY_CHANNEL, PATH_CHANNEL])
        self.rejected: Counter[str] = Counter()
        self.delivered = 0

    def recv(self, timeout: float | None = None) -> LioSamOdometry | LioSamPath | None:
        """The next valid value, or ``None`` at the end of the recording (never waits)."""
        for frame in self._recording:
            try:
                value = decode_output(frame.channel, frame.data)
            except LioSamOutputError as err:
                self.rejected[err.reason] += 1
                continue
            self.delivered += 1
            return value
        return None

    def close(self) -> None:
        return None

    def health(self) -> dict[str, Any]:
        rejected = {f"rejected {k}": v for k, v in self.rejected.items()}
        return {"delivered": self.delivered, **rejected}


class Ingests(Protocol):
    def ingest(self, measurement: Any) -> bool: ...


class PendingOutputs:
    """LIO-SAM output bytes queued until ``feed`` (use without a robot node).

    Pass it as the link's sink (``Ros1LioSamLink.attach``); ``feed(engine)`` then decodes
    and ingests what arrived, on the caller's thread. Undecodable messages are counted.
    """

    def __init__(self) -> None:
        self._queue: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()
        self.rejected: Counter[str] = Counter()

    def __call__(self, channel: str, data: bytes) -> None:
        self._queue.put((channel, data))

    def feed(self, engine: Ingests) -> int:
        """Ingest everything queued so far; the number of values ingested."""
        fed = 0
        while True:
            try:
                channel, data = self._queue.get_nowait()
            except queue.Empty:
                return fed
            try:
                engine.ingest(decode_output(channel, data))
            except LioSamOutputError as err:
                self.rejected[err.reason] += 1
                continue
            fed += 1
