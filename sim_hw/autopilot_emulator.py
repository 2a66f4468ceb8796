"""An ArduPilot-SITL-like Rover autopilot speaking MAVLink 2 over UDP and TCP.

hardware-protocols.md 5.5 (emulator paragraph) and 10: sends to ``127.0.0.1:<udp_port>``
(SITL/MAVProxy's 14550 out) and serves TCP on ``tcp_port`` (SITL's 5760; 0 picks a free
port). It emits HEARTBEAT (1 Hz), SYSTEM_TIME, GPS_RAW_INT, RAW_IMU, SCALED_IMU2,
HIGHRES_IMU, ATTITUDE and ATTITUDE_QUATERNION from ``WorldView`` truth plus IMU noise and
constant bias and GPS noise; honours MAV_CMD_SET_MESSAGE_INTERVAL (COMMAND_ACK) and
REQUEST_DATA_STREAM (groups as ArduPilot Rover, 1 Hz defaults, 0-50 Hz) and answers
TIMESYNC requests. Frames are encoded with pymavlink's generated encoder (v2 truncation,
CRC_EXTRA, optional signing) - independent of the driver, which only uses its parser.

Driven by sim time: ``step(now)`` from the runner thread does all I/O, non-blocking.
Fault hooks: ``inject_garbage``, ``corrupt_next``, ``drop_next``, ``faults`` (a
``FaultInjector`` applied to every frame), ``heartbeat_enabled``; GPS outages come from
``world.gps_available`` (fix_type 1, no position).

Not modelled: parameters, missions, arming, MAVLink routing, vibration, magnetometer
calibration, geoid undulation (``alt`` equals ``alt_ellipsoid``), GPS latency.
"""

from __future__ import annotations

import math
import socket
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_hw.faults import FaultInjector
from sim_hw.interfaces import RobotTruth, WorldView

SIGNING_EPOCH_UNIX_S = 1420070400  # 2015-01-01, hardware-protocols.md 5.4
GRAVITY = 9.80665
_WGS84_A = 6378137.0
_WGS84_E2 = 6.69437999014e-3
#: ArduPilot Rover stream groups (hardware-protocols.md 5.2) for the messages we emit.
STREAM_GROUPS = {1: ("RAW_IMU", "SCALED_IMU2"), 2: ("GPS_RAW_INT",), 10: ("ATTITUDE",),
                 12: ("SYSTEM_TIME",)}  # fmt: skip
DEFAULT_RATES_HZ = {"HEARTBEAT": 1.0, "SYSTEM_TIME": 1.0, "GPS_RAW_INT": 1.0, "RAW_IMU": 1.0,
                    "SCALED_IMU2": 1.0, "ATTITUDE": 1.0, "HIGHRES_IMU": 0.0,
                    "ATTITUDE_QUATERNION": 0.0}  # fmt: skip
MAX_MESSAGE_HZ = 400.0
MAX_STREAM_HZ = 50


@dataclass(frozen=True)
class ImuNoise:
    """White noise (per sample) and constant-bias spread of the emulated IMU, FLU/SI."""

    accel_sigma: float = 0.05
    gyro_sigma: float = 0.002
    accel_bias_sigma: float = 0.05
    gyro_bias_sigma: float = 0.002
    attitude_sigma: float = 0.005


@dataclass(frozen=True)
class GpsNoise:
    """Receiver noise (1 sigma, m) also reported as h_acc/v_acc and eph/epv."""

    horizontal_sigma_m: float = 0.8
    vertical_sigma_m: float = 1.5
    satellites: int = 12


def enu_to_geodetic(east: float, north: float, up: float, lat0: float, lon0: float,
                    alt0: float) -> tuple[float, float, float]:  # fmt: skip
    """Local tangent-plane ENU offset to WGS-84 lat/lon (deg) and height (m)."""
    phi = math.radians(lat0)
    w = math.sqrt(1.0 - _WGS84_E2 * math.sin(phi) ** 2)
    meridian = _WGS84_A * (1.0 - _WGS84_E2) / w**3
    normal = _WGS84_A / w
    lat = lat0 + math.degrees(north / meridian)
    lon = lon0 + math.degrees(east / (normal * math.cos(phi)))
    return lat, lon, alt0 + up


class _Sink:
    """File-like target of pymavlink's ``MAVLink.send``: keeps the last frame."""

    def __init__(self) -> None:
        self.frame = b""

    def write(self, data: bytes) -> None:
        self.frame = bytes(data)


class AutopilotEmulator:
    """One robot's autopilot; call ``step(now)`` often (>= the highest message rate)."""

    def __init__(
        self,
        world: WorldView,
        robot_id: str,
        *,
        udp_port: int | None = None,
        tcp_port: int | None = None,
        host: str = "127.0.0.1",
        system_id: int = 1,
        component_id: int = 1,
        seed: int = 0,
        imu_noise: ImuNoise | None = None,
        gps_noise: GpsNoise | None = None,
        faults: FaultInjector | None = None,
        signing_key: bytes | None = None,
        signing_link_id: int = 0,
        unix_epoch_s: float = 1.7e9,
        accept_message_interval: bool = True,
        ack_commands: bool = True,
    ) -> None:
        self.world, self.robot_id = world, robot_id
        self.imu_noise, self.gps_noise = imu_noise or ImuNoise(), gps_noise or GpsNoise()
        self.faults = faults
        self.unix_epoch_s = unix_epoch_s
        self.accept_message_interval, self.ack_commands = accept_message_interval, ack_commands
        self.heartbeat_enabled = True
        self._rng = np.random.default_rng(seed)
        n = self.imu_noise
        self._accel_bias = self._rng.normal(0.0, n.accel_bias_sigma, 3)
        self._gyro_bias = self._rng.normal(0.0, n.gyro_bias_sigma, 3)
        self._sink = _Sink()
        self._mav = mavlink2.MAVLink(self._sink, srcSystem=system_id, srcComponent=component_id)
        self._parser = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._parser.robust_parsing = True
        if signing_key is not None:
            for mav in (self._mav, self._parser):
                mav.signing.secret_key = signing_key
                mav.signing.link_id = signing_link_id
            self._mav.signing.sign_outgoing = True
        self._boot = world.now()
        self._interval = {k: (1.0 / hz if hz > 0 else 0.0) for k, hz in DEFAULT_RATES_HZ.items()}
        self._next_due = dict.fromkeys(self._interval, self._boot)
        self._udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._udp.bind((host, 0))
        self._udp.setblocking(False)
        self._udp_target = (host, udp_port) if udp_port else None
        self._server: socket.socket | None = None
        self._clients: list[socket.socket] = []
        if tcp_port is not None:
            self._server = socket.create_server((host, tcp_port))
            self._server.setblocking(False)
        self._garbage: list[bytes] = []
        self._corrupt_next = 0
        self._drop_next = 0
        self._delayed: list[tuple[float, bytes]] = []
        self.counts = {"sent": 0, "dropped": 0, "corrupted": 0, "garbage_bytes": 0,
                       "commands": 0, "acks": 0, "udp_send_errors": 0}  # fmt: skip

    # -- public surface ------------------------------------------------------------

    @property
    def tcp_port(self) -> int | None:
        return None if self._server is None else self._server.getsockname()[1]

    def rate_hz(self, name: str) -> float:
        interval = self._interval[name]
        return 0.0 if interval <= 0 else 1.0 / interval

    def next_due(self) -> float:
        """Sim time of the next scheduled message (for the runner's sleep)."""
        due = [self._next_due[k] for k, i in self._interval.items() if i > 0]
        return min(due, default=self.world.now() + 0.1)

    def inject_garbage(self, nbytes: int) -> None:
        self._garbage.append(bytes(self._rng.integers(0, 256, nbytes, dtype=np.uint8)))

    def corrupt_next(self, n: int) -> None:
        """Flip a payload bit in each of the next ``n`` frames (CRC mismatch)."""
        self._corrupt_next += n

    def drop_next(self, n: int) -> None:
        """Silently drop the next ``n`` frames (a sequence gap at the receiver)."""
        self._drop_next += n

    def step(self, now: float) -> None:
        self._accept_clients()
        self._read_commands(now)
        for data in self._garbage:
            self._transmit(data)
            self.counts["garbage_bytes"] += len(data)
        self._garbage.clear()
        for name, interval in self._interval.items():
            if interval <= 0 or now < self._next_due[name]:
                continue
            if name != "HEARTBEAT" or self.heartbeat_enabled:
                self._send(self._encode(name, now), now)
            self._next_due[name] += interval
            if self._next_due[name] <= now:
                self._next_due[name] = now + interval
        ready = [d for d in self._delayed if d[0] <= now]
        self._delayed = [d for d in self._delayed if d[0] > now]
        for _due, frame in ready:
            self._transmit(frame)

    def close(self) -> None:
        for sock in [self._udp, *self._clients] + ([self._server] if self._server else []):
            sock.close()
        self._clients.clear()

    # -- commands ---------------------------------------------------------------------

    def _accept_clients(self) -> None:
        if self._server is None:
            return
        while True:
            try:
                client, _addr = self._server.accept()
            except BlockingIOError:
                return
            client.setblocking(False)
            client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._clients.append(client)

    def _read_commands(self, now: float) -> None:
        chunks: list[bytes] = []
        while True:
            try:
                data, _addr = self._udp.recvfrom(65535)
            except (BlockingIOError, ConnectionRefusedError):
                break
            chunks.append(data)
        for client in list(self._clients):
            try:
                data = client.recv(65535)
            except BlockingIOError:
                continue
            except OSError:
                data = b""
            if data:
                chunks.append(data)
            else:
                self._clients.remove(client)
                client.close()
        for data in chunks:
            for msg in self._parser.parse_buffer(data) or []:
                self._handle_command(msg, now)

    def _handle_command(self, msg: object, now: float) -> None:
        kind = msg.get_type()  # type: ignore[attr-defined]
        if kind == "COMMAND_LONG" and msg.command == 511:  # type: ignore[attr-defined]
            self.counts["commands"] += 1
            result = self._set_interval(int(msg.param1), msg.param2)  # type: ignore[attr-defined]
            if self.ack_commands:
                self.counts["acks"] += 1
                self._send(self._mav.command_ack_encode(511, result), now)
        elif kind == "REQUEST_DATA_STREAM":
            self.counts["commands"] += 1
            rate = min(int(msg.req_message_rate), MAX_STREAM_HZ) if msg.start_stop else 0  # type: ignore[attr-defined]
            stream = int(msg.req_stream_id)  # type: ignore[attr-defined]
            for group_id, names in STREAM_GROUPS.items():
                if stream in (0, group_id):
                    for name in names:
                        self.set_rate(name, float(rate), now)
        elif kind == "TIMESYNC" and msg.tc1 == 0:  # type: ignore[attr-defined]
            boot_ns = round((now - self._boot) * 1e9)
            self._send(self._mav.timesync_encode(boot_ns, msg.ts1), now)  # type: ignore[attr-defined]

    def _set_interval(self, msg_id: int, interval_us: float) -> int:
        name = mavlink2.mavlink_map[msg_id].msgname if msg_id in mavlink2.mavlink_map else ""
        if not self.accept_message_interval or name not in self._interval:
            return mavlink2.MAV_RESULT_UNSUPPORTED
        if interval_us == 0:
            hz = DEFAULT_RATES_HZ[name]
        else:
            hz = 0.0 if interval_us < 0 else min(1e6 / interval_us, MAX_MESSAGE_HZ)
        self.set_rate(name, hz, self.world.now())
        return mavlink2.MAV_RESULT_ACCEPTED

    def set_rate(self, name: str, hz: float, now: float) -> None:
        """Stream ``name`` at ``hz`` (0 stops it) from ``now`` on."""
        self._interval[name] = 1.0 / hz if hz > 0 else 0.0
        self._next_due[name] = now

    # -- encoding ---------------------------------------------------------------------

    def _encode(self, name: str, now: float) -> Any:
        mav, boot_ms = self._mav, int((now - self._boot) * 1e3)
        if name == "HEARTBEAT":
            return mav.heartbeat_encode(10, 3, 0x81, 0, 4)  # rover, ArduPilot, armed|custom
        if name == "SYSTEM_TIME":
            return mav.system_time_encode(int((self.unix_epoch_s + now) * 1e6), boot_ms)
        truth = self.world.robot_truth(self.robot_id)
        if name == "GPS_RAW_INT":
            return self._gps(now, truth)
        n = self.imu_noise
        acc_frd = self._flu_to_frd(truth.specific_force_body + self._accel_bias
                                   + self._rng.normal(0, n.accel_sigma, 3))  # fmt: skip
        gyro_frd = self._flu_to_frd(truth.angular_velocity_body + self._gyro_bias
                                    + self._rng.normal(0, n.gyro_sigma, 3))  # fmt: skip
        usec = int((now - self._boot) * 1e6)
        yaw_ned = math.remainder(math.pi / 2 - truth.yaw + self._rng.normal(0, n.attitude_sigma),
                                 2 * math.pi)  # fmt: skip
        if name == "HIGHRES_IMU":
            return mav.highres_imu_encode(usec, *acc_frd, *gyro_frd, 0.2, 0.0, 0.45,
                                          1013.25, 0.0, 0.0, 25.0, 0x1FFF)  # fmt: skip
        if name in ("RAW_IMU", "SCALED_IMU2"):
            mg = np.clip(np.round(np.array(acc_frd) / (GRAVITY * 1e-3)), -32768, 32767)
            mrad = np.clip(np.round(np.array(gyro_frd) * 1e3), -32768, 32767)
            mg, mrad = mg.astype(int).tolist(), mrad.astype(int).tolist()
            if name == "RAW_IMU":
                return mav.raw_imu_encode(usec, *mg, *mrad, 200, 0, 450)
            return mav.scaled_imu2_encode(boot_ms, *mg, *mrad, 200, 0, 450)
        if name == "ATTITUDE":
            return mav.attitude_encode(boot_ms, 0.0, 0.0, yaw_ned, *gyro_frd)
        q = (math.cos(yaw_ned / 2), 0.0, 0.0, math.sin(yaw_ned / 2))
        return mav.attitude_quaternion_encode(boot_ms, *q, *gyro_frd)

    @staticmethod
    def _flu_to_frd(v: np.ndarray) -> list[float]:
        return [float(v[0]), float(-v[1]), float(-v[2])]

    def _gps(self, now: float, truth: RobotTruth) -> Any:
        g, datum = self.gps_noise, self.world.datum
        usec = int((self.unix_epoch_s + now) * 1e6)  # ArduPilot: GPS time as Unix µs
        if not self.world.gps_available(self.robot_id):
            return self._mav.gps_raw_int_encode(usec, 1, 0, 0, 0, 0xFFFF, 0xFFFF, 0, 0xFFFF, 0)
        sigma = [g.horizontal_sigma_m, g.horizontal_sigma_m, g.vertical_sigma_m]
        position = np.asarray(truth.position, dtype=np.float64)[:3]
        e, nth, u = position + self._rng.normal(0.0, sigma)
        lat, lon, alt = enu_to_geodetic(e, nth, u, datum.latitude_deg, datum.longitude_deg,
                                        datum.altitude_m)  # fmt: skip
        vel = np.asarray(truth.velocity, dtype=np.float64)
        speed_cms = min(round(math.hypot(vel[0], vel[1]) * 100), 0xFFFE)
        cog = round(math.degrees(math.atan2(vel[0], vel[1])) % 360 * 100) % 36000
        alt_mm = round(alt * 1e3)
        return self._mav.gps_raw_int_encode(
            usec, 3, round(lat * 1e7), round(lon * 1e7), alt_mm,
            round(g.horizontal_sigma_m * 100), round(g.vertical_sigma_m * 100),
            speed_cms, cog, g.satellites, alt_mm, int(g.horizontal_sigma_m * 1e3),
            int(g.vertical_sigma_m * 1e3), 0, 0, 0,
        )  # fmt: skip

    # -- transmission -------------------------------------------------------------------

    def _send(self, msg: Any, now: float) -> None:
        if self._mav.signing.sign_outgoing:
            stamp = int((self.unix_epoch_s + now - SIGNING_EPOCH_UNIX_S) * 1e5)
            self._mav.signing.timestamp = max(self._mav.signing.timestamp, stamp)
        self._mav.send(msg)
        frame = self._sink.frame
        self.counts["sent"] += 1
        if self._drop_next:
            self._drop_next -= 1
            self.counts["dropped"] += 1
            return
        if self._corrupt_next:
            self._corrupt_next -= 1
            self.counts["corrupted"] += 1
            frame = frame[:10] + bytes([frame[10] ^ 0x5A]) + frame[11:]
        delay = 0.0
        if self.faults is not None:
            fate = self.faults.apply(frame)
            if fate is None:
                self.counts["dropped"] += 1
                return
            frame, delay = fate
        if delay > 0:
            self._delayed.append((now + delay, frame))
        else:
            self._transmit(frame)

    def _transmit(self, data: bytes) -> None:
        if self._udp_target is not None:
            try:
                self._udp.sendto(data, self._udp_target)
            except OSError:  # nobody listening yet: UDP loses it, as a real link would
                self.counts["udp_send_errors"] += 1
        for client in list(self._clients):
            try:
                client.sendall(data)
            except OSError:
                self._clients.remove(client)
                client.close()
