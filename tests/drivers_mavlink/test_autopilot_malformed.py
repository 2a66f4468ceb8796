"""Malformed input, golden frames, heartbeat loss and signing over real loopback UDP.

A test socket (or an in-process ``AutopilotEmulator`` stepped by the test on sim time)
sends to the driver's ``udpin`` port; the driver's clock is the test world's sim time.
"""

from __future__ import annotations

import socket
import struct
import time
from collections.abc import Iterator

import pytest
from mavlink_world import ParkedRobotWorld
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from drivers.autopilot import Autopilot, SigningConfig
from estimation.types import GpsFix, ImuSample
from sim_hw.autopilot_emulator import AutopilotEmulator
from sim_hw.faults import FaultInjector, PacketFaults

#: hardware-protocols.md 5.1 example v2 HEARTBEAT (sys 1, comp 1).
GOLDEN_HEARTBEAT = bytes.fromhex("fd09000000010100000000000000 0a03000403 12f6".replace(" ", ""))


def mcrf4xx(data: bytes) -> int:
    """CRC-16/MCRF4XX (X.25), written from the spec, independent of pymavlink."""
    crc = 0xFFFF
    for byte in data:
        tmp = byte ^ (crc & 0xFF)
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


def hand_gps_raw_int(seq: int) -> bytes:
    """A v2 GPS_RAW_INT built with struct, truncated to 30 bytes (no extensions)."""
    payload = struct.pack("<QiiiHHHHBB", 123, 473977000, 85456000, 488000, 120, 250, 0, 0, 3, 10)
    header = bytes([0xFD, len(payload), 0, 0, seq, 1, 1]) + (24).to_bytes(3, "little")
    crc = mcrf4xx(header[1:] + payload + bytes([24]))  # CRC_EXTRA of GPS_RAW_INT is 24
    return header + payload + struct.pack("<H", crc)


class Sender:
    """Frames built with pymavlink's encoder, sent from a plain UDP socket."""

    def __init__(self, port: int, system: int = 1) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.addr = ("127.0.0.1", port)
        self.mav = mavlink2.MAVLink(None, srcSystem=system, srcComponent=1)

    def frame(self, msg: object) -> bytes:
        data = msg.pack(self.mav)  # type: ignore[attr-defined]
        self.mav.seq = (self.mav.seq + 1) % 256
        return bytes(data)

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)

    def heartbeat(self) -> bytes:
        return self.frame(self.mav.heartbeat_encode(10, 3, 0, 0, 4))

    def gps(self, lat: int = 473977000) -> bytes:
        return self.frame(self.mav.gps_raw_int_encode(0, 3, lat, 85456000, 488000, 120, 250,
                                                      0, 0, 10))  # fmt: skip


@pytest.fixture
def world() -> ParkedRobotWorld:
    return ParkedRobotWorld()


@pytest.fixture
def driver(world: ParkedRobotWorld) -> Iterator[Autopilot]:
    with Autopilot("udpin:127.0.0.1:0", world.now, heartbeat_timeout=1.5) as link:
        yield link


def drain(link: Autopilot) -> list[GpsFix | ImuSample]:
    """Everything already received (loopback UDP is delivered on sendto)."""
    time.sleep(0.02)
    values = []
    while (value := link.recv(timeout=0.0)) is not None:
        values.append(value)
    return values


def test_golden_frames_decode(driver: Autopilot) -> None:
    sender = Sender(driver.local_address[1])
    sender.send(GOLDEN_HEARTBEAT)
    sender.send(hand_gps_raw_int(seq=1))
    [fix] = drain(driver)
    assert isinstance(fix, GpsFix)
    assert (fix.latitude_deg, fix.longitude_deg, fix.altitude_m) == (47.3977, 8.5456, 488.0)
    assert fix.position_covariance[0, 0] == pytest.approx(1.2**2)  # eph 120, uere 1
    assert fix.position_covariance[2, 2] == pytest.approx(2.5**2)
    health = driver.health()
    assert health.heartbeats == 1 and health.bad_data == 0 and health.seq_gaps == 0


def test_garbage_crc_errors_and_gaps_are_counted_never_delivered(driver: Autopilot) -> None:
    sender = Sender(driver.local_address[1])
    sender.send(b"\x00\x11garbage\x42" + sender.heartbeat())
    bad = bytearray(sender.gps(lat=100000000))
    bad[12] ^= 0x5A  # payload byte: CRC mismatch
    sender.send(bytes(bad))
    crc = bytearray(sender.gps(lat=110000000))
    crc[-1] ^= 0xFF  # CRC byte flipped
    sender.send(bytes(crc))
    sender.frame(sender.mav.heartbeat_encode(10, 3, 0, 0, 4))  # never sent: a gap
    incompat = bytearray(sender.gps(lat=120000000))
    incompat[2] = 0x02  # unknown incompat flag must be dropped
    sender.send(bytes(incompat))
    sender.send(sender.gps())
    values = drain(driver)
    assert [v.latitude_deg for v in values] == [47.3977]
    health = driver.health()
    assert health.rejected["garbage"] == 1
    assert health.rejected["crc"] == 2
    assert health.rejected["incompat_flags"] == 1
    assert health.bad_data == 4
    assert health.seq_gaps == 1 and health.lost_messages == 4  # 3 bad + 1 never sent


def test_truncated_frame_and_foreign_system(driver: Autopilot) -> None:
    sender = Sender(driver.local_address[1])
    sender.send(sender.heartbeat())
    sender.send(sender.gps()[:20])  # cut: swallows what follows until the declared length
    sender.send(sender.heartbeat())
    for _ in range(3):
        sender.send(sender.gps())
    Sender(driver.local_address[1], system=42).send(Sender(0, system=42).gps())
    values = drain(driver)
    assert len(values) == 2 and all(v.latitude_deg == 47.3977 for v in values)
    health = driver.health()
    assert health.heartbeats == 1  # the second one was swallowed by the cut frame (5.6)
    assert health.bad_data == 2
    assert health.rejected["foreign_system"] == 1


def step_until(world: ParkedRobotWorld, emulator: AutopilotEmulator, link: Autopilot,
               seconds: float, dt: float = 0.01) -> list[GpsFix | ImuSample]:  # fmt: skip
    values = []
    end = world.t + seconds
    while world.t < end:
        world.t += dt
        emulator.step(world.t)
        while (value := link.recv(timeout=0.0)) is not None:
            values.append(value)
    return values


def test_heartbeat_loss_on_sim_time(world: ParkedRobotWorld, driver: Autopilot) -> None:
    emulator = AutopilotEmulator(world, "husky", udp_port=driver.local_address[1])
    try:
        step_until(world, emulator, driver, 2.05)
        assert driver.health().heartbeat_ok
        emulator.heartbeat_enabled = False
        step_until(world, emulator, driver, 2.0)
        health = driver.health()
        assert not health.heartbeat_ok and health.heartbeat_losses == 1
        assert health.last_heartbeat_age is not None and health.last_heartbeat_age > 1.5
        emulator.heartbeat_enabled = True
        step_until(world, emulator, driver, 1.0)
        assert driver.health().heartbeat_ok and driver.health().heartbeat_losses == 1
    finally:
        emulator.close()


@pytest.mark.parametrize("driver_key", [b"k" * 32, b"w" * 32, None])
def test_signing_accepts_the_right_key_only(world: ParkedRobotWorld, driver_key: bytes | None,
                                            ) -> None:  # fmt: skip
    signing = SigningConfig(driver_key, link_id=3) if driver_key else None
    with Autopilot("udpin:127.0.0.1:0", world.now, signing=signing) as link:
        emulator = AutopilotEmulator(world, "husky", udp_port=link.local_address[1],
                                     signing_key=b"k" * 32, unix_epoch_s=time.time())  # fmt: skip
        try:
            values = step_until(world, emulator, link, 2.5)
        finally:
            emulator.close()
        health = link.health()
    if driver_key is None:  # a receiver without a key accepts signed frames (5.6)
        assert any(isinstance(v, GpsFix) for v in values) and health.bad_data == 0
    elif driver_key == b"k" * 32:
        assert any(isinstance(v, GpsFix) for v in values) and health.bad_data == 0
        assert health.heartbeats >= 2
    else:
        assert values == [] and health.heartbeats == 0
        assert health.rejected["signature"] == health.bad_data > 10


def test_keyed_driver_rejects_unsigned_frames(world: ParkedRobotWorld) -> None:
    with Autopilot("udpin:127.0.0.1:0", world.now, signing=SigningConfig(b"k" * 32)) as link:
        sender = Sender(link.local_address[1])
        sender.send(sender.heartbeat())
        sender.send(sender.gps())
        assert drain(link) == []
        assert link.health().rejected == {"signature": 2}


def test_fault_injector_losses_are_counted(world: ParkedRobotWorld, driver: Autopilot) -> None:
    faults = FaultInjector(PacketFaults(drop=0.1, corrupt=0.2, truncate=0.05), seed=3)
    emulator = AutopilotEmulator(world, "husky", udp_port=driver.local_address[1], faults=faults)
    try:
        step_until(world, emulator, driver, 0.5)
        emulator.set_rate("HIGHRES_IMU", 100.0, world.t)
        values = step_until(world, emulator, driver, 3.0)
    finally:
        emulator.close()
    health = driver.health()
    assert faults.counts["dropped"] > 10 and faults.counts["corrupted"] > 10
    assert health.rejected.get("crc", 0) >= faults.counts["corrupted"] // 2
    assert health.lost_messages >= faults.counts["dropped"]
    imu = [v for v in values if isinstance(v, ImuSample)]
    assert len(imu) > 150
    assert all(abs(s.linear_acceleration[2] - 9.80665) < 0.5 for s in imu)  # nothing garbled
