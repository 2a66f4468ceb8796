"""The UDP driver with real loopback sockets: malformed input is counted and skipped
(hardware-protocols.md §6.4), URLs, timeouts, typed errors."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest
from test_velodyne_position import EXAMPLE, position_packet
from velodyne_golden import revolution_stream

from drivers.velodyne import (
    PositionPacket,
    VelodyneClosedError,
    VelodyneDriver,
    VelodyneInitError,
)
from drivers.velodyne.assembler import ScanAssembler
from drivers.velodyne.codec import parse_packet
from estimation.types import LidarScan


def hour_clock(offset: float = 100.0) -> Callable[[], float]:
    """Stack time starting at ``offset`` s past an hour and advancing with real time."""
    start = time.monotonic()
    return lambda: offset + time.monotonic() - start


@pytest.fixture
def sender() -> Iterator[socket.socket]:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        yield sock


def drain(driver: VelodyneDriver, timeout: float = 0.0) -> list[LidarScan | PositionPacket]:
    out = []
    while (message := driver.recv(timeout)) is not None:
        out.append(message)
    return out


def expected_scans(packets: list[bytes]) -> list[LidarScan]:
    assembler = ScanAssembler()
    scans = []
    for packet in packets:
        info = parse_packet(packet)
        scans += assembler.add(packet, info, info.timestamp_us * 1e-6)
    return scans


def mutate(packet: bytes, offset: int, value: bytes) -> bytes:
    return packet[:offset] + value + packet[offset + len(value) :]


def test_malformed_datagrams_are_counted_and_never_delivered(sender: socket.socket) -> None:
    good = revolution_stream(3 * 75)
    # Each bad datagram is a near-copy of a good packet (extra points if it got through).
    bad = {
        "wrong_size": good[10][:1000],
        "oversize": good[10] + bytes(42),
        "bad_block_flag": mutate(good[10], 500, b"\x00\x00"),
        "bad_azimuth": mutate(good[10], 2, (40000).to_bytes(2, "little")),
        "unsupported_device": mutate(good[10], 1205, b"\x21"),
    }
    bad_positions = [position_packet(EXAMPLE)[:300], position_packet(EXAMPLE.replace("A", "B"))]
    url = "udp://127.0.0.1:0?position_port=0"
    with VelodyneDriver(url, clock=hour_clock()) as driver:
        data, pos = driver.data_address, driver.position_address
        messages: list[LidarScan | PositionPacket] = []
        for i, packet in enumerate(good):
            sender.sendto(packet, data)
            if i % 40 == 20:
                for datagram in bad.values():
                    sender.sendto(datagram, data)
                for datagram in bad_positions:
                    sender.sendto(datagram, pos)
                sender.sendto(position_packet(EXAMPLE, timestamp_us=100_500_000), pos)
            if i % 10 == 9:
                messages += drain(driver)
        messages += drain(driver, timeout=0.2)
        health = driver.health()
    scans = [m for m in messages if isinstance(m, LidarScan)]
    positions = [m for m in messages if isinstance(m, PositionPacket)]
    rounds = len(range(20, len(good), 40))
    assert dict(health.rejected) == {
        **{reason: rounds for reason in bad},
        "bad_position_packet": 2 * rounds,
    }
    assert health.packets == len(good) and health.scans == len(scans) == 2
    assert health.position_packets == len(positions) == rounds
    assert positions[0].stamp == pytest.approx(100.5) and positions[0].gprmc is not None
    for got, want in zip(scans, expected_scans(good), strict=True):
        assert got.stamp == pytest.approx(want.stamp, abs=1e-9)
        np.testing.assert_array_equal(got.points, want.points)


def test_device_ip_filter_skips_other_sources(sender: socket.socket) -> None:
    url = "udp://127.0.0.1:0?device_ip=192.0.2.7"
    with VelodyneDriver(url, clock=hour_clock()) as driver:
        for packet in revolution_stream(160):
            sender.sendto(packet, driver.data_address)
        assert drain(driver, timeout=0.1) == []
        health = driver.health()
    assert health.rejected["wrong_source"] == 160 and health.packets == 0


def test_recv_times_out_on_the_injected_clock() -> None:
    with VelodyneDriver("udp://127.0.0.1:0", clock=hour_clock()) as driver:
        t0 = time.monotonic()
        assert driver.recv(timeout=0.1) is None
        assert 0.09 <= time.monotonic() - t0 < 1.0


def test_host_stamp_policy_uses_the_clock(sender: socket.socket) -> None:
    with VelodyneDriver("udp://127.0.0.1:0?stamp=host", clock=lambda: 5000.0) as driver:
        for packet in revolution_stream(160):
            sender.sendto(packet, driver.data_address)
        scans = drain(driver, timeout=0.0) + drain(driver, timeout=0.0)
    assert scans and all(abs(s.stamp - 5000.0) < 0.01 for s in scans)


@pytest.mark.parametrize(
    "url",
    ["tcp://127.0.0.1:2368", "udp://127.0.0.1", "udp://127.0.0.1:0?colour=red",
     "udp://127.0.0.1:0?stamp=gps", "pcap:", "pcap:/nonexistent/capture.pcap"],
)  # fmt: skip
def test_bad_configuration_raises_init_error(url: str) -> None:
    with pytest.raises(VelodyneInitError):
        VelodyneDriver(url, clock=hour_clock())


def test_udp_needs_a_clock_and_port_conflicts_are_init_errors() -> None:
    with pytest.raises(VelodyneInitError):
        VelodyneDriver("udp://127.0.0.1:0")
    with VelodyneDriver("udp://127.0.0.1:0", clock=hour_clock()) as first:
        port = first.data_address[1]
        with pytest.raises(VelodyneInitError):
            VelodyneDriver(f"udp://127.0.0.1:{port}", clock=hour_clock())


def test_closed_driver_raises() -> None:
    driver = VelodyneDriver("udp://127.0.0.1:0", clock=hour_clock())
    driver.close()
    driver.close()
    with pytest.raises(VelodyneClosedError):
        driver.recv(0.0)
