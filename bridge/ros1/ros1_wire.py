"""ROS 1 message bytes of ``nav_msgs/Odometry`` and ``nav_msgs/Path``, decoded without ROS.

These are the bytes a TCPROS subscriber receives (what ``rospy.AnyMsg`` hands over and
``rosbag`` stores). ROS 1 serialization (wiki.ros.org/msg, "Serialization"; md5sums as in
ros-zenoh-integration.md §4): little-endian, fields packed in definition order with no
padding; ``time`` = uint32 secs + uint32 nsecs; ``string`` = uint32 length + bytes;
``T[]`` = uint32 count + elements; ``float64[36]`` = 36 elements, no count.

    std_msgs/Header   uint32 seq, time stamp, string frame_id
    nav_msgs/Odometry Header, string child_frame_id,
                      PoseWithCovariance (Pose: Point xyz, Quaternion xyzw; float64[36]),
                      TwistWithCovariance (Twist: Vector3 linear, angular; float64[36])
    nav_msgs/Path     Header, PoseStamped[] (Header, Pose)

Pure Python and numpy, so ``field replay`` decodes a recorded LIO-SAM run with no ROS
installed. Stamps in seconds follow roscpp's ``TimeBase::toSec`` (``sec + 1e-9 * nsec``),
the conversion LIO-SAM itself applies to the stamps it compares (§2.3 rule 4).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from estimation.types import FloatArray

_U32 = struct.Struct("<I")
_TIME = struct.Struct("<II")
_POSE = struct.Struct("<7d")
_COV = struct.Struct("<36d")
_TWIST = struct.Struct("<6d")
#: longest frame id accepted (bytes): a longer one is a corrupt length, not a name
MAX_STRING_BYTES = 4096


class Ros1WireError(ValueError):
    """Bytes that are not the expected ROS 1 message; ``reason`` names the counter."""

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        super().__init__(f"{reason}: {detail}")


def ros1_time(stamp: float) -> tuple[int, int]:
    """``(secs, nsecs)`` of a stamp as ``rospy.Time.from_sec`` makes them (truncated)."""
    secs = int(stamp)
    return secs, int((stamp - secs) * 1_000_000_000)


def ros1_seconds(secs: int, nsecs: int) -> float:
    """A ROS 1 time in seconds as roscpp computes it (``TimeBase::toSec``)."""
    return float(secs) + 1e-9 * float(nsecs)


@dataclass(frozen=True)
class Header:
    seq: int
    stamp: float
    frame_id: str


@dataclass(frozen=True, eq=False)
class Odometry:
    header: Header
    child_frame_id: str
    position: FloatArray  # (3,)
    orientation_xyzw: FloatArray  # (4,)
    pose_covariance: FloatArray  # (6, 6), ROS order x y z rx ry rz


@dataclass(frozen=True, eq=False)
class PoseStamped:
    header: Header
    position: FloatArray
    orientation_xyzw: FloatArray


@dataclass(frozen=True, eq=False)
class Path:
    header: Header
    poses: tuple[PoseStamped, ...]


class _Reader:
    def __init__(self, data: bytes) -> None:
        self._data = data
        self._at = 0

    def unpack(self, layout: struct.Struct) -> tuple[object, ...]:
        end = self._at + layout.size
        if end > len(self._data):
            raise Ros1WireError(
                "truncated", f"{len(self._data)} bytes, needed {end} at offset {self._at}"
            )
        values = layout.unpack_from(self._data, self._at)
        self._at = end
        return values

    def u32(self) -> int:
        return int(self.unpack(_U32)[0])  # type: ignore[call-overload]

    def string(self) -> str:
        length = self.u32()
        if length > MAX_STRING_BYTES:
            raise Ros1WireError("bad_length", f"string of {length} bytes at offset {self._at}")
        raw = self._data[self._at : self._at + length]
        if len(raw) < length:
            raise Ros1WireError("truncated", f"string of {length} bytes at offset {self._at}")
        self._at += length
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError as err:
            raise Ros1WireError("bad_string", str(err)) from None

    def header(self) -> Header:
        seq = self.u32()
        secs, nsecs = self.unpack(_TIME)
        return Header(seq, ros1_seconds(secs, nsecs), self.string())  # type: ignore[arg-type]

    def pose(self) -> tuple[FloatArray, FloatArray]:
        values = np.array(self.unpack(_POSE), dtype=np.float64)
        return values[:3], values[3:]

    def count(self, element_bytes: int) -> int:
        n = self.u32()
        if n * element_bytes > len(self._data) - self._at:
            raise Ros1WireError("bad_length", f"{n} elements do not fit in the message")
        return n

    def end(self) -> None:
        if self._at != len(self._data):
            raise Ros1WireError("trailing_bytes", f"{len(self._data) - self._at} bytes left")


def decode_odometry(data: bytes) -> Odometry:
    """A ``nav_msgs/Odometry`` from its ROS 1 bytes; ``Ros1WireError`` if they are not one."""
    r = _Reader(bytes(data))
    header = r.header()
    child = r.string()
    position, orientation = r.pose()
    covariance = np.array(r.unpack(_COV), dtype=np.float64).reshape(6, 6)
    r.unpack(_TWIST)
    r.unpack(_COV)
    r.end()
    return Odometry(header, child, position, orientation, covariance)


def decode_path(data: bytes) -> Path:
    """A ``nav_msgs/Path`` from its ROS 1 bytes; ``Ros1WireError`` if they are not one."""
    r = _Reader(bytes(data))
    header = r.header()
    poses = []
    for _ in range(r.count(_U32.size + _TIME.size + _U32.size + _POSE.size)):
        pose_header = r.header()
        position, orientation = r.pose()
        poses.append(PoseStamped(pose_header, position, orientation))
    r.end()
    return Path(header, tuple(poses))
