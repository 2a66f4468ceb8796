"""Typed errors of the Velodyne driver (python-can style hierarchy).

``PacketError`` subclasses carry a ``reason``: the key under which the driver
counts the rejected datagram in its health counters (hardware-protocols.md §6.4).
"""

from __future__ import annotations


class VelodyneError(Exception):
    """Base of every error raised by ``drivers.velodyne``."""


class VelodyneInitError(VelodyneError):
    """The driver could not start: bad URL, socket bind failure, unreadable capture."""


class VelodyneClosedError(VelodyneError):
    """An operation on a driver that was already closed."""


class PacketError(VelodyneError):
    """A datagram that is not a well-formed VLP-16 packet; it is counted and skipped."""

    reason = "malformed"


class WrongSizeError(PacketError):
    """A data datagram shorter than 1206 bytes (§6.1)."""

    reason = "wrong_size"


class OversizeError(PacketError):
    """A data datagram longer than 1206 bytes; upstream truncates it, we reject it (§6.4)."""

    reason = "oversize"


class BadBlockFlagError(PacketError):
    """A data block whose flag is not 0xEEFF (§6.1, §6.4)."""

    reason = "bad_block_flag"


class BadAzimuthError(PacketError):
    """A block azimuth outside 0..35999 (§6.1)."""

    reason = "bad_azimuth"


class BadTimestampError(PacketError):
    """A footer timestamp at or past 3,600,000,000 µs (one hour, §6.1)."""

    reason = "bad_timestamp"


class UnsupportedDeviceError(PacketError):
    """A factory byte pair (return mode, product id) this decoder does not handle (§6.1)."""

    reason = "unsupported_device"


class BadPositionPacketError(PacketError):
    """A position datagram of the wrong size or with an invalid NMEA sentence (§6.3)."""

    reason = "bad_position_packet"
