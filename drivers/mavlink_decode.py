"""Pure conversion of decoded pymavlink messages into ``estimation.types`` values.

Implements hardware-protocols.md section 5.1 (units) and 5.3 (the mavros mapping):

* positions and velocities NED -> ENU ``(n, e, d) -> (e, n, -d)``, body FRD -> FLU
  ``(x, y, z) -> (x, -y, -z)``; attitudes ``R_enu_flu = M R_ned_frd F``;
* GPS_RAW_INT covariance by mavros' precedence: h_acc/v_acc of a v2 frame, else
  ``(eph/100 * gps_uere)^2`` and ``(epv/100 * gps_uere)^2``, else unknown (all-NaN
  matrix, standing for mavros' ``cov[0] = -1``);
* IMU scaling mG x 9.80665e-3 m/s^2, mrad/s x 1e-3 rad/s; covariances from the
  mavros parameters (a stdev of 0 gives ``None``: unknown).

Nothing here does I/O or reads a clock: stamps are given by the caller. ``TimeMapper``
(the stamping policy) is state, but pure state fed with receipt times.
"""

from __future__ import annotations

import functools
import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from estimation.types import FloatArray, GpsFix, ImuSample

MILLIG_TO_MS2 = 9.80665e-3
MILLIRAD_TO_RAD = 1e-3
UINT16_UNKNOWN = 0xFFFF
UINT8_UNKNOWN = 0xFF
MAVLINK_V2_MAGIC = 0xFD
#: GPS_FIX_TYPE below which lat/lon carry no position (0 no GPS, 1 no fix).
MIN_FIX_TYPE = 2
#: HIGHRES_IMU fields_updated bits 0-2 (acc) and 3-5 (gyro).
HIGHRES_ACC_GYRO_BITS = 0x3F

_NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])

#: Source rank per IMU message (mavros precedence HIGHRES > SCALED > RAW; SCALED_IMU2,
#: which mavros ignores, ranks between SCALED_IMU and RAW_IMU).
IMU_SOURCE_RANK = {"HIGHRES_IMU": 4, "SCALED_IMU": 3, "SCALED_IMU2": 2, "RAW_IMU": 1}
#: Attitude rank: ATTITUDE_QUATERNION > ATTITUDE (mavros).
ATTITUDE_SOURCE_RANK = {"ATTITUDE_QUATERNION": 2, "ATTITUDE": 1}


class DecodeError(ValueError):
    """A valid frame whose content cannot become a measurement; ``reason`` is a counter key."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


def outranks(rank: int, best: int) -> int:
    """``rank`` if a source of that rank may be used after ``best`` (mavros precedence)."""
    if rank < best:
        raise DecodeError("superseded_source")
    return rank


def ned_to_enu(v: Any) -> FloatArray:
    """World vector NED -> ENU: ``(n, e, d) -> (e, n, -d)``."""
    n, e, d = (float(x) for x in v)
    return np.array([e, n, -d])


def frd_to_flu(v: Any) -> FloatArray:
    """Body vector FRD -> FLU: ``(x, y, z) -> (x, -y, -z)``."""
    x, y, z = (float(c) for c in v)
    return np.array([x, -y, -z])


def _matrix_to_quaternion_xyzw(R: FloatArray) -> FloatArray:
    """Unit quaternion (x, y, z, w), w >= 0, of a rotation matrix (Shepperd's method)."""
    trace = R[0, 0] + R[1, 1] + R[2, 2]
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, s / 4]
    elif R[0, 0] >= R[1, 1] and R[0, 0] >= R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [s / 4, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif R[1, 1] >= R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 1] + R[1, 0]) / s, s / 4, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, s / 4, (R[1, 0] - R[0, 1]) / s]
    quat = np.array(q)
    quat /= np.linalg.norm(quat)
    return -quat if quat[3] < 0 else quat


def _quaternion_wxyz_to_matrix(w: float, x: float, y: float, z: float) -> FloatArray:
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _euler_ned_matrix(roll: float, pitch: float, yaw: float) -> FloatArray:
    """R_ned_frd of aerospace Z-Y-X Euler angles (MAVLink ATTITUDE)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def orientation_enu_flu(R_ned_frd: FloatArray) -> FloatArray:
    """Quaternion (x, y, z, w) of the FLU body in ENU given R_ned_frd (mavros ftf)."""
    return _matrix_to_quaternion_xyzw(_NED_TO_ENU @ R_ned_frd @ _FLU_TO_FRD)


def attitude_orientation(msg: Any) -> FloatArray:
    """ENU/FLU orientation (x, y, z, w) of an ATTITUDE or ATTITUDE_QUATERNION message."""
    if msg.get_type() == "ATTITUDE_QUATERNION":
        q = np.array([msg.q1, msg.q2, msg.q3, msg.q4], dtype=float)
        norm = float(np.linalg.norm(q))
        if not np.all(np.isfinite(q)) or norm < 1e-6:
            raise DecodeError("non_finite", "ATTITUDE_QUATERNION q")
        return orientation_enu_flu(_quaternion_wxyz_to_matrix(*(q / norm)))
    angles = (msg.roll, msg.pitch, msg.yaw)
    if not all(math.isfinite(a) for a in angles):
        raise DecodeError("non_finite", "ATTITUDE angles")
    return orientation_enu_flu(_euler_ned_matrix(*angles))


def imu_vectors(msg: Any) -> tuple[FloatArray, FloatArray]:
    """(angular velocity rad/s, linear acceleration m/s^2), both FLU, of an IMU message."""
    kind = msg.get_type()
    if kind == "HIGHRES_IMU":
        if not msg.fields_updated & HIGHRES_ACC_GYRO_BITS:
            raise DecodeError("imu_no_fields", "HIGHRES_IMU updates neither acc nor gyro")
        gyro = np.array([msg.xgyro, msg.ygyro, msg.zgyro], dtype=float)
        acc = np.array([msg.xacc, msg.yacc, msg.zacc], dtype=float)
    elif kind in ("SCALED_IMU", "SCALED_IMU2", "RAW_IMU"):
        gyro = np.array([msg.xgyro, msg.ygyro, msg.zgyro], dtype=float) * MILLIRAD_TO_RAD
        acc = np.array([msg.xacc, msg.yacc, msg.zacc], dtype=float) * MILLIG_TO_MS2
    else:
        raise DecodeError("not_imu", kind)
    if not (np.all(np.isfinite(gyro)) and np.all(np.isfinite(acc))):
        raise DecodeError("non_finite", kind)
    return frd_to_flu(gyro), frd_to_flu(acc)


@dataclass(frozen=True, slots=True)
class ImuCovariances:
    """mavros' IMU noise parameters (hardware-protocols.md 5.3); 0 means unknown."""

    linear_acceleration_stdev: float = 0.0003
    angular_velocity_stdev: float = math.radians(0.02)
    orientation_stdev: float = 1.0

    @staticmethod
    @functools.lru_cache(maxsize=16)
    def _diag(stdev: float) -> FloatArray | None:  # read-only, so safely shared
        if stdev <= 0.0:
            return None
        cov = np.eye(3) * stdev**2
        cov.setflags(write=False)
        return cov

    def linear_acceleration(self) -> FloatArray | None:
        return self._diag(self.linear_acceleration_stdev)

    def angular_velocity(self) -> FloatArray | None:
        return self._diag(self.angular_velocity_stdev)

    def orientation(self) -> FloatArray | None:
        return self._diag(self.orientation_stdev)


def imu_sample(
    msg: Any, stamp: float, orientation_xyzw: FloatArray | None, cov: ImuCovariances
) -> ImuSample:
    """An ``ImuSample`` from an IMU message, with the latest attitude if one is given."""
    gyro, acc = imu_vectors(msg)
    return ImuSample(
        stamp=stamp,
        angular_velocity=gyro,
        linear_acceleration=acc,
        orientation_xyzw=orientation_xyzw,
        angular_velocity_covariance=cov.angular_velocity(),
        linear_acceleration_covariance=cov.linear_acceleration(),
        orientation_covariance=cov.orientation() if orientation_xyzw is not None else None,
    )


def gps_covariance(msg: Any, gps_uere: float = 1.0) -> tuple[FloatArray, str]:
    """ENU position covariance (m^2) of GPS_RAW_INT and its kind, by mavros' precedence.

    Kinds: ``"diagonal_known"`` (v2 frame with h_acc, v_acc > 0), ``"approximated"``
    (``diag((eph/100 uere)^2, (eph/100 uere)^2, (epv/100 uere)^2)`` when both DOPs are
    known, as mavros global_position.cpp) and ``"unknown"`` (all NaN).
    """
    is_v2 = bool(msg.get_msgbuf()) and msg.get_msgbuf()[0] == MAVLINK_V2_MAGIC
    if is_v2 and msg.h_acc > 0 and msg.v_acc > 0:
        h, v = msg.h_acc * 1e-3, msg.v_acc * 1e-3
        return np.diag([h * h, h * h, v * v]), "diagonal_known"
    if msg.eph != UINT16_UNKNOWN and msg.epv != UINT16_UNKNOWN:
        h, v = msg.eph * 1e-2 * gps_uere, msg.epv * 1e-2 * gps_uere
        return np.diag([h * h, h * h, v * v]), "approximated"
    return np.full((3, 3), np.nan), "unknown"


def gps_fix(msg: Any, stamp: float, gps_uere: float = 1.0) -> GpsFix:
    """A ``GpsFix`` from GPS_RAW_INT; raises ``DecodeError("gps_no_fix")`` below a 2D fix.

    Altitude policy: the ellipsoid height ``alt_ellipsoid`` when the v2 extension
    carries one, else ``alt`` (MSL; no geoid model here, unlike mavros' egm96).
    """
    if msg.fix_type < MIN_FIX_TYPE:
        raise DecodeError("gps_no_fix", f"fix_type {msg.fix_type}")
    lat, lon = msg.lat * 1e-7, msg.lon * 1e-7
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise DecodeError("gps_out_of_range", f"lat {lat} lon {lon}")
    altitude = (msg.alt_ellipsoid if msg.alt_ellipsoid != 0 else msg.alt) * 1e-3
    cov, _kind = gps_covariance(msg, gps_uere)
    cov.setflags(write=False)
    satellites = 0 if msg.satellites_visible == UINT8_UNKNOWN else int(msg.satellites_visible)
    return GpsFix(
        stamp=stamp,
        latitude_deg=lat,
        longitude_deg=lon,
        altitude_m=altitude,
        position_covariance=cov,
        fix_type=int(msg.fix_type),
        satellites=satellites,
    )


def message_time_us(msg: Any) -> int | None:
    """The autopilot's own time of a message in µs (``time_usec`` or ``time_boot_ms``)."""
    usec = getattr(msg, "time_usec", None)
    if usec is not None:
        return int(usec)
    boot_ms = getattr(msg, "time_boot_ms", None)
    return None if boot_ms is None else int(boot_ms) * 1000


class TimeMapper:
    """Maps autopilot time to the local clock (hardware-protocols.md 5.6, mavros timesync).

    Policy, best source first:

    1. TIMESYNC round trips: offset = ts1 + rtt/2 - tc1, taking the sample with the
       smallest round trip among the last ``window`` ones;
    2. SYSTEM_TIME: offset = receipt - time_boot_ms, the smallest of the last
       ``window`` (latency only ever adds);
    3. none yet: the caller stamps with the receipt time.

    ``time_usec`` values above ``UNIX_THRESHOLD_US`` are Unix time (ArduPilot's
    GPS_RAW_INT) and are brought to boot time with SYSTEM_TIME's unix - boot; a boot
    time that runs backwards means a reboot and resets the mapping.
    """

    UNIX_THRESHOLD_US = 10**15  # 2001-09-09 as Unix time; 31 years of uptime otherwise
    MAX_RTT_S = 0.5

    def __init__(self, window: int = 16) -> None:
        self._timesync: deque[tuple[float, float]] = deque(maxlen=window)  # (rtt, offset)
        self._system: deque[float] = deque(maxlen=window)
        self._unix_minus_boot_us: int | None = None
        self._last_boot_ms = -1

    @property
    def source(self) -> str:
        if self._timesync:
            return "timesync"
        return "system_time" if self._system else "receipt"

    def reset(self) -> None:
        self._timesync.clear()
        self._system.clear()
        self._unix_minus_boot_us = None

    def on_system_time(self, time_unix_usec: int, time_boot_ms: int, received_at: float) -> None:
        if time_boot_ms < self._last_boot_ms:
            self.reset()
        self._last_boot_ms = time_boot_ms
        self._system.append(received_at - time_boot_ms * 1e-3)
        if time_unix_usec > self.UNIX_THRESHOLD_US:
            self._unix_minus_boot_us = time_unix_usec - time_boot_ms * 1000

    def on_timesync_reply(self, tc1_ns: int, ts1_ns: int, received_at: float) -> bool:
        """Take a reply to our request (ts1 = our send time); False when implausible."""
        sent_at = ts1_ns * 1e-9
        rtt = received_at - sent_at
        if not 0.0 <= rtt <= self.MAX_RTT_S:
            return False
        self._timesync.append((rtt, sent_at + rtt / 2 - tc1_ns * 1e-9))
        return True

    def to_local(self, autopilot_us: int | None) -> float | None:
        """Local-clock stamp of an autopilot time, or ``None`` when it cannot be mapped."""
        if autopilot_us is None or autopilot_us <= 0:
            return None
        if autopilot_us > self.UNIX_THRESHOLD_US:
            if self._unix_minus_boot_us is None:
                return None
            autopilot_us -= self._unix_minus_boot_us
        if self._timesync:
            offset = min(self._timesync)[1]
        elif self._system:
            offset = min(self._system)
        else:
            return None
        return autopilot_us * 1e-6 + offset
