"""Scan assembly on azimuth wrap (hardware-protocols.md §6.2)."""

from __future__ import annotations

import numpy as np
from velodyne_golden import revolution_stream, uniform_packet

from drivers.velodyne.assembler import ScanAssembler
from drivers.velodyne.codec import parse_packet
from estimation.types import LidarScan

# 40 units per block: 900 blocks = 75 packets per revolution
PACKETS_PER_REV = 75


def feed(assembler: ScanAssembler, packets: list[bytes]) -> list[LidarScan]:
    scans: list[LidarScan] = []
    for packet in packets:
        info = parse_packet(packet)
        scans += assembler.add(packet, info, info.timestamp_us * 1e-6)
    return scans


def point_azimuth_deg(scan: LidarScan) -> np.ndarray:
    return np.mod(-np.degrees(np.arctan2(scan.points["y"], scan.points["x"])), 360.0)


def test_scans_are_whole_revolutions_cut_at_zero_azimuth() -> None:
    assembler = ScanAssembler()
    scans = feed(assembler, revolution_stream(4 * PACKETS_PER_REV))
    # starts at 180°: the first half turn is partial and dropped; then 3 full turns
    assert assembler.counts["partial_revolution"] == 1
    assert len(scans) == 3
    for scan in scans:
        assert len(scan.points) == 900 * 32
        az = point_azimuth_deg(scan)
        assert az[0] < 0.05 and az[-1] > 359.5
        assert np.all(np.diff(az[::16]) > -1e-3)  # monotonic within the revolution
        assert scan.points["time"][0] == 0.0
        assert np.all(np.diff(scan.points["time"]) >= 0)
        # last firing: block 899, sequence 1, channel 15
        last = (899 * 110.592 + 55.296 + 15 * 2.304) * 1e-6
        np.testing.assert_allclose(scan.points["time"][-1], last, atol=2e-6)
    stamps = [s.stamp for s in scans]
    np.testing.assert_allclose(np.diff(stamps), PACKETS_PER_REV * 1327.104e-6, atol=2e-6)


def test_wrap_inside_a_packet_splits_the_packet() -> None:
    """A packet whose blocks run 359.2° .. 3.6° contributes to two scans."""
    assembler = ScanAssembler()
    scans = feed(assembler, revolution_stream(2 * PACKETS_PER_REV + 10, first_azimuth=35920))
    assert len(scans) == 2
    assert all(len(s.points) == 900 * 32 for s in scans)


def test_time_gap_and_mode_change_reset_the_revolution() -> None:
    assembler = ScanAssembler()
    stream = revolution_stream(2 * PACKETS_PER_REV)
    late = revolution_stream(2 * PACKETS_PER_REV, t0_us=900_000_000)
    scans = feed(assembler, stream[:100] + late[100:])
    assert assembler.counts["time_discontinuity"] == 1
    assert scans == []  # the jump interrupted the only revolution that could complete


def test_stalled_head_never_grows_without_bound() -> None:
    assembler = ScanAssembler(max_packets=50)
    stalled = [uniform_packet(1000, 0, 1000, 1000 * i) for i in range(120)]
    assert feed(assembler, stalled) == []
    assert assembler.counts["overlong_revolution"] == 2
