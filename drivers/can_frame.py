"""``can.Message`` <-> Linux SocketCAN frame bytes, for raw taps and replay (drivers.raw).

Layout (linux/can.h, as read from a raw CAN socket; host byte order is little-endian on
every platform the stack runs on, so it is written explicitly as little-endian):

- ``struct can_frame``, 16 bytes: u32 ``can_id``, u8 ``len`` (the DLC), u8 pad, u8 res0,
  u8 len8_dlc, 8 data bytes (zero padded);
- ``struct canfd_frame``, 72 bytes: u32 ``can_id``, u8 ``len``, u8 ``flags`` (BRS 0x01,
  ESI 0x02), 2 reserved bytes, 64 data bytes — used only for frames with more than
  8 data bytes, which a classic CAN bus cannot carry but python-can can hand over.

``can_id`` holds the identifier in bits 0-28 with the flags EFF (bit 31, 29-bit id),
RTR (bit 30, remote request) and ERR (bit 29, error frame, class bits in the id; section
9.2 of hardware-protocols.md). A remote frame carries no data; its ``len`` is the
requested DLC. A standard (11-bit) id keeps all 29 id bits here: the kernel never
delivers more than 11, python-can's virtual bus can, and replay must see what live saw.
"""

from __future__ import annotations

import struct

import can

CAN_EFF_FLAG = 0x80000000
CAN_RTR_FLAG = 0x40000000
CAN_ERR_FLAG = 0x20000000
CAN_EFF_MASK = 0x1FFFFFFF
CANFD_BRS = 0x01
CANFD_ESI = 0x02
CAN_MTU = 16
CANFD_MTU = 72

_CAN_FRAME = struct.Struct("<IBBBB8s")
_CANFD_FRAME = struct.Struct("<IBBBB64s")


class CanFrameError(ValueError):
    """Bytes that are not a ``struct can_frame`` / ``canfd_frame``."""


def pack(msg: can.Message) -> bytes:
    """The SocketCAN bytes of ``msg`` (16, or 72 for more than 8 data bytes)."""
    can_id = int(msg.arbitration_id) & CAN_EFF_MASK
    if msg.is_extended_id:
        can_id |= CAN_EFF_FLAG
    if msg.is_remote_frame:
        can_id |= CAN_RTR_FLAG
    if msg.is_error_frame:
        can_id |= CAN_ERR_FLAG
    data = bytes(msg.data)
    if len(data) > 8:
        if len(data) > 64:
            raise CanFrameError(f"{len(data)} data bytes: more than a CAN FD frame holds")
        flags = (CANFD_BRS if msg.bitrate_switch else 0) | (CANFD_ESI if msg.error_state_indicator
                                                           else 0)
        return _CANFD_FRAME.pack(can_id, len(data), flags, 0, 0, data)
    length = int(msg.dlc) if msg.is_remote_frame else len(data)
    return _CAN_FRAME.pack(can_id, length & 0xFF, 0, 0, 0, b"" if msg.is_remote_frame else data)


def unpack(raw: bytes, timestamp: float = 0.0) -> can.Message:
    """The ``can.Message`` a driver received, from the bytes ``pack`` wrote."""
    if len(raw) == CAN_MTU:
        can_id, length, _pad, _res0, _len8, payload = _CAN_FRAME.unpack(raw)
        fd, flags = False, 0
        if length > 8:
            raise CanFrameError(f"can_frame len {length} > 8")
    elif len(raw) == CANFD_MTU:
        can_id, length, flags, _res0, _res1, payload = _CANFD_FRAME.unpack(raw)
        fd = True
        if length > 64:
            raise CanFrameError(f"canfd_frame len {length} > 64")
    else:
        raise CanFrameError(f"{len(raw)} bytes is neither a can_frame (16) nor canfd_frame (72)")
    remote = bool(can_id & CAN_RTR_FLAG) and not fd
    return can.Message(
        timestamp=timestamp,
        arbitration_id=can_id & CAN_EFF_MASK,
        is_extended_id=bool(can_id & CAN_EFF_FLAG),
        is_remote_frame=remote,
        is_error_frame=bool(can_id & CAN_ERR_FLAG),
        is_fd=fd,
        bitrate_switch=bool(flags & CANFD_BRS),
        error_state_indicator=bool(flags & CANFD_ESI),
        dlc=length,
        data=b"" if remote else payload[:length],
        check=False,
    )
