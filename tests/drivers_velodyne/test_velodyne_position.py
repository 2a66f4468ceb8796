"""Position packets and $GPRMC parsing (hardware-protocols.md §6.3)."""

from __future__ import annotations

import struct
from datetime import UTC, datetime

import pytest

from drivers.velodyne.errors import BadPositionPacketError
from drivers.velodyne.position import PpsStatus, parse_gprmc, parse_position_packet
from sim_hw.vlp16_emulator import gprmc_sentence

# The classic NMEA example sentence, with its published checksum 6A.
EXAMPLE = "$GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W*6A"


def position_packet(nmea: str, timestamp_us: int = 1_234_567, pps: int = 2) -> bytes:
    packet = bytearray(512)
    struct.pack_into("<IB", packet, 198, timestamp_us, pps)
    text = nmea.encode("ascii") + b"\r\n" if nmea else b""
    packet[206 : 206 + len(text)] = text
    return bytes(packet)


def test_parse_reference_sentence() -> None:
    fix = parse_gprmc(EXAMPLE)
    assert fix.valid
    assert fix.utc == datetime(2094, 3, 23, 12, 35, 19, tzinfo=UTC)
    assert fix.latitude_deg == pytest.approx(48 + 7.038 / 60)
    assert fix.longitude_deg == pytest.approx(11 + 31.0 / 60)
    assert fix.speed_m_s == pytest.approx(22.4 * 1852 / 3600)
    assert fix.course_deg == pytest.approx(84.4)
    assert fix.magnetic_variation_deg == pytest.approx(-3.1)
    assert fix.mode is None


def test_southern_western_hemispheres_and_mode() -> None:
    body = "GPRMC,081836.75,A,3751.65,S,14507.36,W,000.0,360.0,130998,011.3,E,D"
    checksum = 0
    for ch in body.encode():
        checksum ^= ch
    fix = parse_gprmc(f"${body}*{checksum:02X}")
    assert fix.latitude_deg == pytest.approx(-(37 + 51.65 / 60))
    assert fix.longitude_deg == pytest.approx(-(145 + 7.36 / 60))
    assert fix.utc == datetime(2098, 9, 13, 8, 18, 36, 750000, tzinfo=UTC)
    assert fix.magnetic_variation_deg == pytest.approx(11.3)
    assert fix.mode == "D"


def test_no_fix_sentence_has_empty_position() -> None:
    body = "GPRMC,000001.00,V,,,,,,,010125,,,N"
    checksum = 0
    for ch in body.encode():
        checksum ^= ch
    fix = parse_gprmc(f"${body}*{checksum:02X}")
    assert not fix.valid
    assert fix.latitude_deg is None and fix.speed_m_s is None and fix.mode == "N"


@pytest.mark.parametrize(
    "sentence",
    [
        EXAMPLE.replace("*6A", "*6B"),  # checksum mismatch
        EXAMPLE.replace("4807", "4808"),  # payload changed, checksum kept
        "$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47",
        "GPRMC without dollar",
    ],
)
def test_malformed_sentences_raise(sentence: str) -> None:
    with pytest.raises(ValueError):
        parse_gprmc(sentence)


def test_position_packet_fields() -> None:
    packet = parse_position_packet(position_packet(EXAMPLE, 987_654, 2), stamp=42.0)
    assert packet.stamp == 42.0 and packet.timestamp_us == 987_654
    assert packet.pps_status is PpsStatus.LOCKED
    assert packet.nmea == EXAMPLE and packet.gprmc is not None
    empty = parse_position_packet(position_packet("", pps=0), stamp=0.0)
    assert empty.gprmc is None and empty.pps_status is PpsStatus.NONE


@pytest.mark.parametrize(
    "payload",
    [
        position_packet(EXAMPLE)[:511],
        position_packet(EXAMPLE) + b"\0",
        position_packet(EXAMPLE, pps=4),
        position_packet(EXAMPLE.replace("*6A", "*00")),
        position_packet(EXAMPLE, timestamp_us=3_600_000_000),
        position_packet(EXAMPLE)[:206] + b"\xff\xfe" + bytes(304),
    ],
)
def test_bad_position_packets_raise(payload: bytes) -> None:
    with pytest.raises(BadPositionPacketError):
        parse_position_packet(payload, stamp=0.0)


def test_emulator_sentence_parses_back() -> None:
    """The emulator's independent NMEA writer and the driver's parser agree."""
    utc = datetime(2025, 6, 1, 13, 5, 9, 250000, tzinfo=UTC)
    fix = parse_gprmc(gprmc_sentence(utc, True, -33.8688, 151.2093, 1.5, 270.0))
    assert fix.utc == utc and fix.valid
    assert fix.latitude_deg == pytest.approx(-33.8688, abs=1e-6)
    assert fix.longitude_deg == pytest.approx(151.2093, abs=1e-6)
    assert fix.speed_m_s == pytest.approx(1.5, abs=0.01)
    assert fix.course_deg == pytest.approx(270.0)
