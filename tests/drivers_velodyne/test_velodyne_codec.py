"""Codec against hand-built golden packets (hardware-protocols.md §6.1, §6.2, §8)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from velodyne_golden import LASER_ELEVATION_DEG, golden_packet

from drivers.velodyne.assembler import to_lidar_scan
from drivers.velodyne.codec import PACKET_DTYPE, decode_packets, parse_packet
from drivers.velodyne.errors import (
    BadAzimuthError,
    BadBlockFlagError,
    BadTimestampError,
    OversizeError,
    UnsupportedDeviceError,
    WrongSizeError,
)

AZIMUTHS = [9000 + 40 * b for b in range(12)]
DISTANCES = [[(1000 + 10 * b + k) for k in range(32)] for b in range(12)]
REFLECT = [[(b * 32 + k) % 256 for k in range(32)] for b in range(12)]


def expected_point(b: int, k: int, dual: bool = False) -> tuple[float, ...]:
    """Scalar reference of §6.1/§6.2: xyz, ring, time offset (s) of slot (b, k)."""
    laser, seq = k % 16, k // 16
    step = 80 if dual else 40
    group = b // 2 if dual else b
    base = AZIMUTHS[2 * group] if dual else AZIMUTHS[b]
    azimuth = (base + step * (laser * 2.304 + seq * 55.296) / 110.592) / 100.0
    omega = math.radians(LASER_ELEVATION_DEG[laser])
    d = DISTANCES[b][k] * 0.002
    alpha = math.radians(azimuth)
    x = d * math.cos(omega) * math.cos(alpha)
    y = -d * math.cos(omega) * math.sin(alpha)
    z = d * math.sin(omega)
    ring = sorted(LASER_ELEVATION_DEG).index(LASER_ELEVATION_DEG[laser])
    time = ((2 * group + seq) * 55.296 + laser * 2.304) * 1e-6
    return x, y, z, float(ring), time


def test_golden_packet_points_match_spec_table() -> None:
    packet = golden_packet(AZIMUTHS, DISTANCES, REFLECT, timestamp_us=123_456)
    info = parse_packet(packet)
    assert info.timestamp_us == 123_456
    assert (info.first_azimuth, info.last_azimuth, info.wraps) == (9000, 9440, False)
    points = decode_packets(packet, [10.0])
    expected = np.array([expected_point(b, k) for b in range(12) for k in range(32)])
    np.testing.assert_allclose(points.x, expected[:, 0], atol=1e-9)
    np.testing.assert_allclose(points.y, expected[:, 1], atol=1e-9)
    np.testing.assert_allclose(points.z, expected[:, 2], atol=1e-9)
    np.testing.assert_array_equal(points.ring, expected[:, 3])
    np.testing.assert_allclose(points.time - 10.0, expected[:, 4], atol=1e-9)
    np.testing.assert_array_equal(points.intensity, np.ravel(REFLECT))


def test_known_geometry_of_single_slots() -> None:
    """Azimuth 90° looks to the right (REP-103 -y); laser 0 is -15°, laser 15 is +15°."""
    distances = [[0] * 32 for _ in range(12)]
    distances[0][0] = 5000  # 10 m, laser 0 (-15°), first firing
    distances[0][31] = 2500  # 5 m, laser 15 (+15°), second sequence
    packet = golden_packet([9000] * 12, distances)
    scan = to_lidar_scan(decode_packets(packet, [0.0]), "velodyne")
    assert len(scan.points) == 2
    first, last = scan.points
    np.testing.assert_allclose([first["x"], first["y"], first["z"]],
                               [0.0, -10 * math.cos(math.radians(15)),
                                -10 * math.sin(math.radians(15))], atol=1e-5)  # fmt: skip
    assert first["ring"] == 0 and last["ring"] == 15
    np.testing.assert_allclose(last["z"], 5 * math.sin(math.radians(15)), atol=1e-5)
    np.testing.assert_allclose(last["time"], (55.296 + 15 * 2.304) * 1e-6, rtol=1e-6)


def test_ring_order_sorts_lasers_by_elevation() -> None:
    packet = golden_packet(AZIMUTHS, DISTANCES)
    points = decode_packets(packet, [0.0])
    elevation = np.degrees(np.arcsin(points.z / np.hypot(np.hypot(points.x, points.y), points.z)))
    order = np.argsort(points.ring[:16])
    assert np.all(np.diff(elevation[:16][order]) > 0)
    assert points.ring[1] == 8 and points.ring[14] == 7  # +1° and -1°


def test_dual_return_pairs_share_azimuth_and_firing_times() -> None:
    azimuths = [AZIMUTHS[2 * (b // 2)] for b in range(12)]
    packet = golden_packet(azimuths, DISTANCES, return_mode=0x39)
    points = decode_packets(packet, [0.0])
    expected = np.array([expected_point(b, k, dual=True) for b in range(12) for k in range(32)])
    np.testing.assert_allclose(points.x, expected[:, 0], atol=1e-9)
    np.testing.assert_allclose(points.time, expected[:, 4], atol=1e-12)
    # block 3, sequence 1, channel 5 fires 177.408 µs after the packet timestamp
    np.testing.assert_allclose(points.time[3 * 32 + 16 + 5], 177.408e-6, rtol=1e-9)


def test_no_return_slots_are_dropped_from_scans() -> None:
    distances = [[0 if (b + k) % 3 == 0 else 1000 for k in range(32)] for b in range(12)]
    scan = to_lidar_scan(decode_packets(golden_packet(AZIMUTHS, distances), [5.0]), "v")
    assert len(scan.points) == sum(1 for b in range(12) for k in range(32) if (b + k) % 3)
    assert scan.points["time"][0] == 0.0 and scan.stamp > 5.0


def test_batch_decoding_equals_per_packet_decoding() -> None:
    packets = [golden_packet([(a + 500 * i) % 36000 for a in AZIMUTHS], DISTANCES)
               for i in range(5)]  # fmt: skip
    batch = decode_packets(b"".join(packets), [0.0, 1.0, 2.0, 3.0, 4.0])
    for i, packet in enumerate(packets):
        single = decode_packets(packet, [float(i)])
        np.testing.assert_array_equal(batch.x[i * 384 : (i + 1) * 384], single.x)
        np.testing.assert_array_equal(batch.time[i * 384 : (i + 1) * 384], single.time)


@pytest.mark.parametrize(
    ("packet", "error"),
    [
        (golden_packet(AZIMUTHS, DISTANCES)[:1205], WrongSizeError),
        (golden_packet(AZIMUTHS, DISTANCES) + b"\0", OversizeError),
        (golden_packet(AZIMUTHS, DISTANCES, flag=0xDDFF), BadBlockFlagError),
        (golden_packet([36000] * 12, DISTANCES), BadAzimuthError),
        (golden_packet(AZIMUTHS, DISTANCES, timestamp_us=3_600_000_000), BadTimestampError),
        (golden_packet(AZIMUTHS, DISTANCES, product=0x21), UnsupportedDeviceError),
        (golden_packet(AZIMUTHS, DISTANCES, return_mode=0x30), UnsupportedDeviceError),
    ],
)
def test_malformed_packets_raise_typed_errors(packet: bytes, error: type[Exception]) -> None:
    with pytest.raises(error):
        parse_packet(packet)


def test_one_bad_block_flag_rejects_the_packet() -> None:
    packet = bytearray(golden_packet(AZIMUTHS, DISTANCES))
    packet[700:702] = b"\xff\xdd"  # block 7
    with pytest.raises(BadBlockFlagError, match="block 7"):
        parse_packet(bytes(packet))


def test_packet_header_fields_equal_the_structured_dtype_reading() -> None:
    """``parse_packet``'s one-``struct`` read gives what the packet layout (PACKET_DTYPE)
    says, on packets with random azimuths, wraps included."""
    rng = np.random.default_rng(7)
    for _ in range(200):
        start = int(rng.integers(0, 36000))
        step = int(rng.integers(1, 400))
        azimuths = [(start + step * b) % 36000 for b in range(12)]
        stamp = int(rng.integers(0, 3_600_000_000))
        packet = golden_packet(azimuths, DISTANCES, timestamp_us=stamp)
        record = np.frombuffer(packet, dtype=PACKET_DTYPE, count=1)[0]
        az = record["blocks"]["azimuth"].astype(int)
        info = parse_packet(packet)
        assert info.timestamp_us == int(record["timestamp"]) == stamp
        assert (info.first_azimuth, info.last_azimuth) == (az[0], az[-1])
        assert info.wraps == bool(np.any(np.diff(az) < -18000))
        assert info.return_mode == int(record["return_mode"])
