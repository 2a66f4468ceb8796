"""Codec for Clearpath Lynx motor controllers on CAN (Husky A300).

Pure functions and value types, no I/O: identifiers, message ids and payloads as
given in ``reference/hardware-protocols.md`` section 2, and SocketCAN error-frame
classes from section 9.2.

- Identifier (2.1): 29-bit extended, ``id = (msg_id << 7) | can_id``.
- Velocity demand (2.3): DLC 4, little-endian float32 rad/s times the joint direction.
- Feedback and status (2.3): DLC 5, ``[u8 index][float32 | uint32]`` little-endian.

Every check that the reference driver lacks (2.3, "robustness gap") is made here:
the full id, the frame kind, the DLC and the index range. A frame that fails one
raises ``LynxDecodeError`` whose ``reason`` is a short counter name.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum

CAN_ID_BITS = 7
CAN_ID_MASK = (1 << CAN_ID_BITS) - 1
EXTENDED_ID_MASK = 0x1FFFFFFF
#: SocketCAN ``CAN_ERR_FLAG``; python-can clears it from ``arbitration_id`` on socketcan
#: but log files and other back-ends may keep it (section 9.2).
CAN_ERR_FLAG = 0x20000000

DEMAND_DLC = 4
INDEXED_DLC = 5

_FLOAT = struct.Struct("<f")
_INDEXED_FLOAT = struct.Struct("<Bf")
_INDEXED_U32 = struct.Struct("<BI")


class MessageId(IntEnum):
    """Lynx message groups the stack decodes (section 2.2)."""

    VELOCITY_DEMAND = 0x606B
    FEEDBACK = 0x7000
    STATUS = 0x7001
    DEBUG = 0x7002


class FeedbackIndex(IntEnum):
    """Indices of the FEEDBACK message (section 2.3)."""

    CURRENT = 0
    VOLTAGE = 1
    VELOCITY = 2
    TRAVEL = 3


class StatusIndex(IntEnum):
    """Indices of the STATUS message (section 2.3); 0 and 4-6 carry uint32."""

    VERSION = 0
    MOTOR_TEMP = 1
    MCU_TEMP = 2
    PCB_TEMP = 3
    STATUS_FLAGS = 4
    WARNING_FLAGS = 5
    ERROR_FLAGS = 6


_U32_STATUS = frozenset(
    {StatusIndex.VERSION, StatusIndex.STATUS_FLAGS, StatusIndex.WARNING_FLAGS,
     StatusIndex.ERROR_FLAGS}
)


@dataclass(frozen=True, slots=True)
class Joint:
    """One wheel's controller: CAN id, sign between wheel-forward and motor, and side."""

    name: str
    can_id: int
    direction: int
    side: str


#: The A300's four controllers (section 2.1).
A300_JOINTS: tuple[Joint, ...] = (
    Joint("rear_left", 101, +1, "left"),
    Joint("front_left", 102, +1, "left"),
    Joint("front_right", 103, -1, "right"),
    Joint("rear_right", 104, -1, "right"),
)

#: SocketCAN error classes (bits of the error frame id), section 9.2.
ERROR_CLASSES: dict[int, str] = {
    0x1: "tx_timeout",
    0x2: "lost_arbitration",
    0x4: "controller",
    0x8: "protocol",
    0x10: "transceiver",
    0x20: "no_ack",
    0x40: "bus_off",
    0x80: "bus_error",
    0x100: "restarted",
}


class LynxDecodeError(ValueError):
    """A frame that is not a valid Lynx frame; ``reason`` names the check that failed."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


@dataclass(frozen=True, slots=True)
class VelocityDemand:
    can_id: int
    rad_s: float


@dataclass(frozen=True, slots=True)
class Feedback:
    can_id: int
    index: FeedbackIndex
    value: float


@dataclass(frozen=True, slots=True)
class Status:
    """A status value: float for temperatures (deg C), int for version and flags."""

    can_id: int
    index: StatusIndex
    value: float | int


@dataclass(frozen=True, slots=True)
class ErrorFrame:
    """A bus error report (section 9.2): the set error classes and the raw data."""

    classes: frozenset[str]
    data: bytes

    @property
    def bus_off(self) -> bool:
        return "bus_off" in self.classes

    @property
    def restarted(self) -> bool:
        return "restarted" in self.classes


LynxMessage = VelocityDemand | Feedback | Status


@dataclass(frozen=True, slots=True)
class FirmwareVersion:
    """STATUS index 0: major/minor/patch in bytes 3..1, bit 0 = debug build."""

    major: int
    minor: int
    patch: int
    debug: bool

    @staticmethod
    def from_u32(value: int) -> FirmwareVersion:
        return FirmwareVersion(
            (value >> 24) & 0xFF, (value >> 16) & 0xFF, (value >> 8) & 0xFF, bool(value & 1)
        )

    def __str__(self) -> str:
        return f"{self.major}.{self.minor}.{self.patch}" + ("-debug" if self.debug else "")


def arbitration_id(msg_id: int, can_id: int) -> int:
    """The 29-bit identifier of ``msg_id`` for controller ``can_id`` (section 2.1)."""
    if not 0 <= can_id <= CAN_ID_MASK:
        raise ValueError(f"can_id {can_id} does not fit in {CAN_ID_BITS} bits")
    return ((msg_id << CAN_ID_BITS) | can_id) & EXTENDED_ID_MASK


def split_id(arb_id: int) -> tuple[int, int]:
    """``(msg_id, can_id)`` of a 29-bit identifier."""
    arb_id &= EXTENDED_ID_MASK
    return arb_id >> CAN_ID_BITS, arb_id & CAN_ID_MASK


def encode_velocity_demand(rad_s: float) -> bytes:
    """DLC-4 payload of a demand already multiplied by the joint direction."""
    if not math.isfinite(rad_s):
        raise ValueError(f"velocity demand must be finite, got {rad_s}")
    return _FLOAT.pack(rad_s)


def encode_feedback(index: FeedbackIndex, value: float) -> bytes:
    return _INDEXED_FLOAT.pack(int(index), value)


def encode_status(index: StatusIndex, value: float | int) -> bytes:
    if index in _U32_STATUS:
        return _INDEXED_U32.pack(int(index), int(value))
    return _INDEXED_FLOAT.pack(int(index), float(value))


def decode_error_frame(arb_id: int, data: bytes) -> ErrorFrame:
    """Error classes from an error frame's id (section 9.2); the flag bit may be set."""
    bits = arb_id & ~CAN_ERR_FLAG & EXTENDED_ID_MASK
    classes = frozenset(name for bit, name in ERROR_CLASSES.items() if bits & bit)
    return ErrorFrame(classes, bytes(data))


def decode(
    arb_id: int,
    data: bytes,
    *,
    is_extended_id: bool = True,
    is_remote_frame: bool = False,
    known_can_ids: frozenset[int] | None = None,
) -> LynxMessage:
    """Decode one data frame, or raise ``LynxDecodeError`` with the failed check.

    Error frames are not data frames: test ``is_error_frame`` first and call
    ``decode_error_frame`` (section 9.2). Reasons: ``remote_frame``,
    ``standard_id``, ``unknown_id`` (message id or controller), ``wrong_dlc``,
    ``index_out_of_range``, ``non_finite``.
    """
    if is_remote_frame:
        raise LynxDecodeError("remote_frame", f"RTR frame 0x{arb_id:X}")
    if not is_extended_id:
        raise LynxDecodeError("standard_id", f"11-bit id 0x{arb_id:X}")
    msg_id, can_id = split_id(arb_id)
    if known_can_ids is not None and can_id not in known_can_ids:
        raise LynxDecodeError("unknown_id", f"controller {can_id} in id 0x{arb_id:X}")
    if msg_id == MessageId.VELOCITY_DEMAND:
        _check_dlc(data, DEMAND_DLC, arb_id)
        value = _FLOAT.unpack(data)[0]
        _check_finite(value, arb_id)
        return VelocityDemand(can_id, value)
    if msg_id == MessageId.FEEDBACK:
        _check_dlc(data, INDEXED_DLC, arb_id)
        index, value = _INDEXED_FLOAT.unpack(data)
        if index not in FeedbackIndex._value2member_map_:
            raise LynxDecodeError("index_out_of_range", f"feedback index {index}")
        _check_finite(value, arb_id)
        return Feedback(can_id, FeedbackIndex(index), value)
    if msg_id == MessageId.STATUS:
        _check_dlc(data, INDEXED_DLC, arb_id)
        index = data[0]
        if index not in StatusIndex._value2member_map_:
            raise LynxDecodeError("index_out_of_range", f"status index {index}")
        status_index = StatusIndex(index)
        if status_index in _U32_STATUS:
            return Status(can_id, status_index, _INDEXED_U32.unpack(data)[1])
        value = _INDEXED_FLOAT.unpack(data)[1]
        _check_finite(value, arb_id)
        return Status(can_id, status_index, value)
    raise LynxDecodeError("unknown_id", f"message id 0x{msg_id:X} in id 0x{arb_id:X}")


def _check_dlc(data: bytes, expected: int, arb_id: int) -> None:
    if len(data) != expected:
        raise LynxDecodeError(
            "wrong_dlc", f"id 0x{arb_id:X} has {len(data)} bytes, expected {expected}"
        )


def _check_finite(value: float, arb_id: int) -> None:
    if not math.isfinite(value):
        raise LynxDecodeError("non_finite", f"id 0x{arb_id:X} carries {value}")
