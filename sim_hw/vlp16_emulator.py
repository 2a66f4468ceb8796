"""An emulated Velodyne VLP-16: ray-casts the world, sends byte-faithful UDP packets.

hardware-protocols.md §6 and §10. Data packets (1206 bytes, strongest return,
product 0x22) leave at the firing timing of §6.2: one packet per 12 blocks of
110.592 µs, i.e. 753.5 packets/s (the "754" of the spec) at any rpm, a full
revolution every 60/rpm s. Position packets (512 bytes) with a ``$GPRMC``
sentence go to the position port at ``position_rate_hz``.

Bytes are written here with plain numpy/struct from the spec's layout, not
with ``drivers.velodyne``, so the driver's decoder and this encoder check each
other. ``step(now)`` emits everything due up to sim time ``now``; a runner
thread calls it. All rays of a step are cast in one vectorised ``raycast``.

Not modelled: intensity physics (reflectivity is a constant), beam divergence,
dual return, the per-laser calibration offsets, motion during a step (the robot
pose is read once per ``step``), roll/pitch of the base, and the telnet/HTTP
configuration interface.
"""

from __future__ import annotations

import math
import socket
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime

import numpy as np

from sim_hw.faults import FaultInjector
from sim_hw.interfaces import WorldView

Send = Callable[[bytes, tuple[str, int]], None]

_VERTICAL_DEG = np.array([-15, 1, -13, 3, -11, 5, -9, 7, -7, 9, -5, 11, -3, 13, -1, 15], float)
_BLOCKS, _SLOTS, _BLOCK_BYTES = 12, 32, 100
_BLOCK_US, _SEQUENCE_US, _FIRING_US = 110.592, 55.296, 2.304
PACKET_PERIOD_S = _BLOCKS * _BLOCK_US * 1e-6
_US_PER_HOUR = 3_600_000_000
_WGS84_A, _WGS84_E2 = 6378137.0, 6.69437999014e-3
_KNOTS_PER_M_S = 3600.0 / 1852.0

# Firing offset (s) and laser of each of the 384 slots of a packet, block-major.
_slot = np.arange(_SLOTS)
_channel, _sequence = _slot % 16, _slot // 16
_SLOT_OFFSET_S = (
    (2 * np.arange(_BLOCKS)[:, None] + _sequence) * _SEQUENCE_US + _channel * _FIRING_US
).ravel() * 1e-6
_SLOT_ELEVATION = np.tile(np.deg2rad(_VERTICAL_DEG[_channel]), _BLOCKS)


@dataclass
class Vlp16Config:
    """Where the emulated sensor sits and where it sends."""

    robot_id: str
    destination: tuple[str, int]
    position_destination: tuple[str, int] | None = None
    mount_xyz: tuple[float, float, float] = (0.0, 0.0, 0.5)
    mount_yaw: float = 0.0
    rpm: float = 600.0
    start_azimuth_deg: float = 0.0
    min_range_m: float = 0.4
    max_range_m: float = 100.0
    range_noise_m: float = 0.0
    reflectivity: int = 100
    position_rate_hz: float = 1.0
    max_backlog_s: float = 0.2
    seed: int = 0


@dataclass
class Vlp16Faults:
    """VLP-16-specific faults per data packet, on top of ``FaultInjector``'s."""

    oversize: float = 0.0
    oversize_extra_bytes: int = 42
    bad_flag: float = 0.0


@dataclass
class EmulatorCounts:
    packets: int = 0
    position_packets: int = 0
    skipped_packets: int = 0
    oversize: int = 0
    bad_flag: int = 0
    send_errors: int = 0
    faults: dict[str, int] = field(default_factory=dict)


def gprmc_sentence(utc: datetime, valid: bool, lat: float, lon: float, speed: float,
                   course: float) -> str:  # fmt: skip
    """A ``$GPRMC`` sentence with checksum (no CR/LF); empty position when not valid."""
    hhmmss = f"{utc:%H%M%S}.{utc.microsecond // 10000:02d}"
    if valid:
        lat_txt = f"{int(abs(lat)):02d}{(abs(lat) % 1) * 60:08.5f},{'N' if lat >= 0 else 'S'}"
        lon_txt = f"{int(abs(lon)):03d}{(abs(lon) % 1) * 60:08.5f},{'E' if lon >= 0 else 'W'}"
        motion = f"{speed * _KNOTS_PER_M_S:.2f},{course % 360.0:.1f}"
    else:
        lat_txt, lon_txt, motion = ",", ",", ","
    body = f"GPRMC,{hhmmss},{'A' if valid else 'V'},{lat_txt},{lon_txt},{motion},{utc:%d%m%y},,,"
    body += "A" if valid else "N"
    checksum = 0
    for byte in body.encode("ascii"):
        checksum ^= byte
    return f"${body}*{checksum:02X}"


class Vlp16Emulator:
    """One VLP-16 on one robot of ``world``; call ``step(now)`` with advancing sim time."""

    def __init__(
        self,
        world: WorldView,
        config: Vlp16Config,
        faults: FaultInjector | None = None,
        vlp_faults: Vlp16Faults | None = None,
        send: Send | None = None,
    ) -> None:
        self.world = world
        self.config = config
        self.faults = faults
        self.vlp_faults = vlp_faults or Vlp16Faults()
        self.counts = EmulatorCounts()
        self._rng = np.random.default_rng(config.seed)
        self._socket: socket.socket | None = None
        if send is None:
            self._socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            send = self._sendto
        self._send = send
        self._next_packet: float | None = None
        self._next_position: float | None = None
        self._delayed: list[tuple[float, bytes, tuple[str, int]]] = []

    def _sendto(self, payload: bytes, destination: tuple[str, int]) -> None:
        assert self._socket is not None
        self._socket.sendto(payload, destination)

    def close(self) -> None:
        if self._socket is not None:
            self._socket.close()
            self._socket = None

    def azimuth_deg(self, t: np.ndarray | float) -> np.ndarray:
        """Head azimuth (degrees, clockwise from forward) at sim time ``t``."""
        return np.mod(self.config.start_azimuth_deg + self.config.rpm * 6.0 * np.asarray(t), 360.0)

    def step(self, now: float) -> None:
        """Send every data and position packet due up to sim time ``now``."""
        if self._next_packet is None:
            self._next_packet = self._next_position = now
        if now - self._next_packet > self.config.max_backlog_s:
            behind = int((now - self._next_packet) / PACKET_PERIOD_S)
            self.counts.skipped_packets += behind
            self._next_packet += behind * PACKET_PERIOD_S
        due = math.floor((now - self._next_packet) / PACKET_PERIOD_S) + 1
        if due > 0:
            starts = self._next_packet + PACKET_PERIOD_S * np.arange(due)
            self._next_packet += due * PACKET_PERIOD_S
            for packet in self.build_packets(starts):
                self._emit(packet, self.config.destination, now)
                self.counts.packets += 1
        destination = self.config.position_destination
        if destination is not None and self.config.position_rate_hz > 0:
            assert self._next_position is not None
            while self._next_position <= now:
                self._emit(self.build_position_packet(self._next_position), destination, now)
                self.counts.position_packets += 1
                self._next_position += 1.0 / self.config.position_rate_hz
        self._flush_delayed(now)

    def _sensor_pose(self) -> tuple[np.ndarray, float]:
        truth = self.world.robot_truth(self.config.robot_id)
        position = np.zeros(3)
        position[: len(truth.position)] = np.asarray(truth.position, float)[:3]
        c, s = math.cos(truth.yaw), math.sin(truth.yaw)
        mx, my, mz = self.config.mount_xyz
        origin = position + np.array([c * mx - s * my, s * mx + c * my, mz])
        return origin, truth.yaw + self.config.mount_yaw

    def ranges(self, starts: np.ndarray) -> np.ndarray:
        """Ray-cast distances (m, nan for no return) of every slot, (len(starts), 384)."""
        origin, yaw = self._sensor_pose()
        times = starts[:, None] + _SLOT_OFFSET_S
        heading = yaw - np.deg2rad(self.azimuth_deg(times))
        cos_el = np.cos(_SLOT_ELEVATION)
        directions = np.stack(
            [cos_el * np.cos(heading), cos_el * np.sin(heading),
             np.broadcast_to(np.sin(_SLOT_ELEVATION), heading.shape)], axis=-1,
        ).reshape(-1, 3)  # fmt: skip
        origins = np.broadcast_to(origin, directions.shape)
        r = self.world.raycast(origins, directions, self.config.max_range_m)
        r = np.asarray(r, float).reshape(len(starts), _BLOCKS * _SLOTS)
        if self.config.range_noise_m > 0:
            r = r + self._rng.normal(0.0, self.config.range_noise_m, r.shape)
        return r

    def build_packets(self, starts: np.ndarray) -> list[bytes]:
        """Encode one data packet per start time (s, first firing) from the spec layout."""
        n = len(starts)
        r = self.ranges(starts)
        ok = np.isfinite(r) & (r >= self.config.min_range_m) & (r <= self.config.max_range_m)
        units = np.where(ok, np.rint(np.where(ok, r, 0.0) / 0.002), 0).astype(np.uint32)
        units = np.minimum(units, 0xFFFF)
        block_times = starts[:, None] + np.arange(_BLOCKS) * _BLOCK_US * 1e-6
        azimuth = np.rint(self.azimuth_deg(block_times) * 100).astype(np.int64) % 36000
        out = np.zeros((n, 1206), np.uint8)
        blocks = out[:, :1200].reshape(n, _BLOCKS, _BLOCK_BYTES)
        blocks[:, :, 0], blocks[:, :, 1] = 0xFF, 0xEE
        blocks[:, :, 2], blocks[:, :, 3] = azimuth & 0xFF, azimuth >> 8
        slots = blocks[:, :, 4:].reshape(n, _BLOCKS, _SLOTS, 3)
        units = units.reshape(n, _BLOCKS, _SLOTS)
        slots[..., 0], slots[..., 1] = units & 0xFF, units >> 8
        slots[..., 2] = np.where(units > 0, self.config.reflectivity, 0)
        stamp_us = np.rint(starts * 1e6).astype(np.int64) % _US_PER_HOUR
        out[:, 1200:1204] = stamp_us.astype("<u4").view(np.uint8).reshape(n, 4)
        out[:, 1204], out[:, 1205] = 0x37, 0x22
        return [self._vlp_fault(row.tobytes()) for row in out]

    def _vlp_fault(self, payload: bytes) -> bytes:
        f = self.vlp_faults
        if f.bad_flag > 0 and self._rng.random() < f.bad_flag:
            data = bytearray(payload)
            block = int(self._rng.integers(_BLOCKS))
            data[block * _BLOCK_BYTES : block * _BLOCK_BYTES + 2] = b"\x00\x00"
            payload = bytes(data)
            self.counts.bad_flag += 1
        if f.oversize > 0 and self._rng.random() < f.oversize:
            payload += bytes(self._rng.integers(0, 256, f.oversize_extra_bytes, np.uint8))
            self.counts.oversize += 1
        return payload

    def build_position_packet(self, t: float) -> bytes:
        """A 512-byte position packet at sim time ``t`` (treated as POSIX seconds UTC)."""
        truth = self.world.robot_truth(self.config.robot_id)
        datum = self.world.datum
        lat0 = math.radians(datum.latitude_deg)
        w = math.sqrt(1.0 - _WGS84_E2 * math.sin(lat0) ** 2)
        meridian, normal = _WGS84_A * (1 - _WGS84_E2) / w**3, _WGS84_A / w
        east, north = float(truth.position[0]), float(truth.position[1])
        lat = datum.latitude_deg + math.degrees(north / meridian)
        lon = datum.longitude_deg + math.degrees(east / (normal * math.cos(lat0)))
        ve, vn = float(truth.velocity[0]), float(truth.velocity[1])
        course = math.degrees(math.atan2(ve, vn))
        valid = self.world.gps_available(self.config.robot_id)
        utc = datetime.fromtimestamp(t, UTC)
        nmea = gprmc_sentence(utc, valid, lat, lon, math.hypot(ve, vn), course)
        packet = bytearray(512)
        struct.pack_into("<IB", packet, 198, round(t * 1e6) % _US_PER_HOUR, 2 if valid else 0)
        text = (nmea + "\r\n").encode("ascii")
        packet[206 : 206 + len(text)] = text
        return bytes(packet)

    def _emit(self, payload: bytes, destination: tuple[str, int], now: float) -> None:
        if self.faults is not None:
            fate = self.faults.apply(payload)
            self.counts.faults = dict(self.faults.counts)
            if fate is None:
                return
            payload, delay = fate
            if delay > 0:
                self._delayed.append((now + delay, payload, destination))
                return
        self._transmit(payload, destination)

    def _flush_delayed(self, now: float) -> None:
        due = [d for d in self._delayed if d[0] <= now]
        self._delayed = [d for d in self._delayed if d[0] > now]
        for _, payload, destination in due:
            self._transmit(payload, destination)

    def _transmit(self, payload: bytes, destination: tuple[str, int]) -> None:
        try:
            self._send(payload, destination)
        except OSError:
            self.counts.send_errors += 1
