"""VLP-16 position packets and their NMEA ``$GPRMC`` sentence (hardware-protocols.md §6.3).

A position packet is a 512-byte UDP payload (port 8308): a u32 µs-past-the-hour
timestamp at offset 198, the PPS status byte at 202 and, from 206, the last NMEA
sentence the sensor received from its GPS, CR/LF terminated and null padded.
Without a GPS the sentence area is empty and ``gprmc`` is ``None``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from datetime import UTC, datetime
from enum import IntEnum

from drivers.velodyne.errors import BadPositionPacketError

POSITION_PACKET_SIZE = 512
TIMESTAMP_OFFSET = 198
PPS_OFFSET = 202
NMEA_OFFSET = 206
KNOT_M_S = 1852.0 / 3600.0


class PpsStatus(IntEnum):
    """Byte 202 of a position packet."""

    NONE = 0
    SYNCHRONIZING = 1
    LOCKED = 2
    ERROR = 3


@dataclass(frozen=True, slots=True)
class Gprmc:
    """A parsed ``$GPRMC`` (recommended minimum) sentence, SI units.

    Fields that the sentence leaves empty (e.g. position without a fix) are ``None``.
    ``course_deg`` is true course over ground, clockwise from north.
    """

    utc: datetime | None
    valid: bool
    latitude_deg: float | None
    longitude_deg: float | None
    speed_m_s: float | None
    course_deg: float | None
    magnetic_variation_deg: float | None
    mode: str | None


@dataclass(frozen=True, slots=True)
class PositionPacket:
    """A decoded position packet; ``stamp`` is resolved like a data packet's."""

    stamp: float
    timestamp_us: int
    pps_status: PpsStatus
    gprmc: Gprmc | None
    nmea: str


def nmea_checksum(body: str) -> int:
    """XOR of the characters between ``$`` and ``*``."""
    value = 0
    for byte in body.encode("ascii"):
        value ^= byte
    return value


def _float(text: str) -> float | None:
    return float(text) if text else None


def _angle(text: str, hemisphere: str, degree_digits: int, negative: str) -> float | None:
    """``ddmm.mmmm`` / ``dddmm.mmmm`` with its hemisphere letter to signed degrees."""
    if not text:
        return None
    if hemisphere not in ("N", "S", "E", "W"):
        raise ValueError(f"bad hemisphere {hemisphere!r}")
    degrees = int(text[:degree_digits]) + float(text[degree_digits:]) / 60.0
    return -degrees if hemisphere == negative else degrees


def _utc(time_text: str, date_text: str) -> datetime | None:
    if not time_text or not date_text:
        return None
    hh, mm, ss = int(time_text[0:2]), int(time_text[2:4]), float(time_text[4:])
    day, month, year = int(date_text[0:2]), int(date_text[2:4]), 2000 + int(date_text[4:6])
    whole = int(ss)
    micro = round((ss - whole) * 1e6)
    return datetime(year, month, day, hh, mm, whole, micro, tzinfo=UTC)


def parse_gprmc(sentence: str) -> Gprmc:
    """Parse one ``$GPRMC`` (or ``$GNRMC``) sentence; ``ValueError`` if it is malformed."""
    sentence = sentence.strip()
    if not sentence.startswith("$") or "*" not in sentence:
        raise ValueError(f"not an NMEA sentence: {sentence[:40]!r}")
    body, _, checksum = sentence[1:].rpartition("*")
    if len(checksum) != 2 or int(checksum, 16) != nmea_checksum(body):
        raise ValueError(f"NMEA checksum mismatch in {sentence[:40]!r}")
    fields = body.split(",")
    if fields[0] not in ("GPRMC", "GNRMC") or len(fields) < 12:
        raise ValueError(f"not an RMC sentence: {fields[0]!r} with {len(fields)} fields")
    if fields[2] not in ("A", "V"):
        raise ValueError(f"bad RMC status {fields[2]!r}")
    speed_knots = _float(fields[7])
    variation = _float(fields[10])
    if variation is not None and fields[11] == "W":
        variation = -variation
    return Gprmc(
        utc=_utc(fields[1], fields[9]),
        valid=fields[2] == "A",
        latitude_deg=_angle(fields[3], fields[4], 2, "S"),
        longitude_deg=_angle(fields[5], fields[6], 3, "W"),
        speed_m_s=None if speed_knots is None else speed_knots * KNOT_M_S,
        course_deg=_float(fields[8]),
        magnetic_variation_deg=variation,
        mode=fields[12] if len(fields) > 12 and fields[12] else None,
    )


def parse_position_packet(data: bytes | bytearray | memoryview, stamp: float) -> PositionPacket:
    """Decode a 512-byte position packet; ``BadPositionPacketError`` if it is malformed."""
    if len(data) != POSITION_PACKET_SIZE:
        raise BadPositionPacketError(
            f"position packet of {len(data)} bytes, expected {POSITION_PACKET_SIZE}"
        )
    (timestamp_us,) = struct.unpack_from("<I", data, TIMESTAMP_OFFSET)
    if timestamp_us >= 3_600_000_000:
        raise BadPositionPacketError(f"timestamp {timestamp_us} µs is past the hour")
    pps = data[PPS_OFFSET]
    if pps > PpsStatus.ERROR:
        raise BadPositionPacketError(f"PPS status byte {pps} outside 0..3")
    raw = bytes(data[NMEA_OFFSET:]).split(b"\x00", 1)[0]
    try:
        nmea = raw.decode("ascii").strip()
        gprmc = parse_gprmc(nmea) if nmea else None
    except (UnicodeDecodeError, ValueError) as exc:
        raise BadPositionPacketError(f"bad NMEA in position packet: {exc}") from exc
    return PositionPacket(stamp, timestamp_us, PpsStatus(pps), gprmc, nmea)
