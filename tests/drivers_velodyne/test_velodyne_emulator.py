"""The emulated VLP-16 in process: rates, bytes, geometry against the room, faults."""

from __future__ import annotations

import socket
from collections import Counter

import numpy as np
import pytest
from test_velodyne_driver import drain, hour_clock
from velodyne_room_world import RoomWorld

from drivers.velodyne import VelodyneDriver
from drivers.velodyne.assembler import ScanAssembler
from drivers.velodyne.codec import parse_packet
from estimation.types import LidarScan
from sim_hw.faults import FaultInjector, PacketFaults
from sim_hw.vlp16_emulator import Vlp16Config, Vlp16Emulator, Vlp16Faults

MOUNT = (0.2, 0.0, 0.5)


def collect(duration: float, dt: float = 0.01, **config: object) -> tuple[RoomWorld, list]:
    world = RoomWorld()
    sent: list[tuple[bytes, tuple[str, int]]] = []
    cfg = Vlp16Config("husky", ("127.0.0.1", 2368), ("127.0.0.1", 8308), mount_xyz=MOUNT,
                      **config)  # type: ignore[arg-type]  # fmt: skip
    emulator = Vlp16Emulator(world, cfg, send=lambda p, d: sent.append((p, d)))
    for i in range(round(duration / dt) + 1):
        world.t = 3600.0 + dt * i
        emulator.step(world.t)
    return world, sent


def to_world(world: RoomWorld, scan: LidarScan) -> np.ndarray:
    c, s = np.cos(world.robot_yaw), np.sin(world.robot_yaw)
    origin = np.array([world.robot_xy[0] + c * MOUNT[0], world.robot_xy[1] + s * MOUNT[0], 0.5])
    p = np.stack([scan.points["x"], scan.points["y"], scan.points["z"]], axis=1).astype(float)
    return origin + p @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T


def test_packet_and_position_rates_follow_sim_time() -> None:
    _, sent = collect(1.0)
    data = [p for p, d in sent if d[1] == 2368]
    positions = [p for p, d in sent if d[1] == 8308]
    assert len(data) == 754  # 753.5/s: t = 0 .. 1.0 inclusive
    assert len(positions) == 2 and all(len(p) == 512 for p in positions)
    stamps = np.array([int.from_bytes(p[1200:1204], "little") for p in data])
    np.testing.assert_allclose(np.diff(stamps), 1327.104, atol=1.0)
    assert all(p[1204:1206] == b"\x37\x22" for p in data)


def test_block_azimuths_follow_the_head_rotation() -> None:
    _, sent = collect(0.05, start_azimuth_deg=10.0)
    packet = sent[0][0]
    azimuths = [int.from_bytes(packet[100 * b + 2 : 100 * b + 4], "little") for b in range(12)]
    # 600 rpm = 3600°/s; blocks 110.592 µs apart -> 0.398° per block
    expected = [round(100 * (10.0 + 3600.0 * 110.592e-6 * b)) for b in range(12)]
    assert azimuths == expected
    assert all(packet[100 * b : 100 * b + 2] == b"\xff\xee" for b in range(12))


def test_decoded_points_lie_on_the_room_walls() -> None:
    world, sent = collect(0.35)
    assembler = ScanAssembler()
    scans = []
    for payload, dest in sent:
        if dest[1] == 2368:
            info = parse_packet(payload)
            scans += assembler.add(payload, info, info.timestamp_us * 1e-6)
    assert len(scans) == 2
    for scan in scans:
        assert 28_900 <= len(scan.points) <= 28_970  # 1808.4 firings x 16, all hit a wall
        assert np.abs(world.distance_to_surface(to_world(world, scan))).max() < 5e-3
    assert scans[1].stamp - scans[0].stamp == pytest.approx(0.1, abs=1e-4)
    # straight ahead on the +1° laser: the wall x = 5 seen from the sensor
    p = scans[0].points
    forward = p[(p["ring"] == 8) & (np.abs(p["y"]) < 0.01) & (p["x"] > 0)]
    sensor_x = world.robot_xy[0] + np.cos(world.robot_yaw) * MOUNT[0]
    horizontal = (world.x1 - sensor_x) / np.cos(world.robot_yaw)
    assert len(forward) >= 1
    np.testing.assert_allclose(forward["x"], horizontal, atol=0.01)


def test_backlog_is_skipped_not_burst() -> None:
    world = RoomWorld()
    sent: list[bytes] = []
    emulator = Vlp16Emulator(world, Vlp16Config("husky", ("127.0.0.1", 2368)),
                             send=lambda p, d: sent.append(p))  # fmt: skip
    emulator.step(0.0)
    emulator.step(5.0)
    assert emulator.counts.skipped_packets > 3000
    assert len(sent) < 200


def expected_reason(payload: bytes) -> str | None:
    """What the spec says a receiver must do with a datagram (§6.1, §6.4), judged here."""
    if len(payload) != 1206:
        return "oversize" if len(payload) > 1206 else "wrong_size"
    if any(payload[100 * b : 100 * b + 2] != b"\xff\xee" for b in range(12)):
        return "bad_block_flag"
    return None


def test_faults_reach_the_driver_as_counted_rejections() -> None:
    world = RoomWorld()
    injector = FaultInjector(PacketFaults(drop=0.05, truncate=0.05), seed=3)
    vlp_faults = Vlp16Faults(oversize=0.05, bad_flag=0.05)
    wire: list[bytes] = []
    with (
        VelodyneDriver("udp://127.0.0.1:0", clock=hour_clock(3600.0)) as driver,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx,
    ):

        def send(payload: bytes, destination: tuple[str, int]) -> None:
            wire.append(payload)
            tx.sendto(payload, destination)

        cfg = Vlp16Config("husky", driver.data_address, mount_xyz=MOUNT)
        emulator = Vlp16Emulator(world, cfg, faults=injector, vlp_faults=vlp_faults, send=send)
        messages = []
        for i in range(41):
            world.t = 3600.0 + 0.01 * i
            emulator.step(world.t)
            messages += drain(driver)
        messages += drain(driver, timeout=0.2)
        health = driver.health()
    counts = emulator.counts
    assert counts.oversize > 0 and counts.bad_flag > 0
    assert injector.counts["truncated"] > 0 and injector.counts["dropped"] > 0
    assert len(wire) == counts.packets - injector.counts["dropped"] == health.datagrams
    reasons = Counter(r for r in map(expected_reason, wire) if r is not None)
    assert health.rejected == reasons
    assert health.packets == len(wire) - reasons.total()
    assert len(messages) >= 2
    for scan in messages:
        assert np.abs(world.distance_to_surface(to_world(world, scan))).max() < 5e-3
