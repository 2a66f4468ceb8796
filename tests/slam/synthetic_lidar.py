"""Synthetic lidar-inertial data for the SLAM tests: an analytic room, a smooth trajectory.

The room is an axis-aligned box (floor, ceiling, four walls) with a few boxes and
vertical cylinders inside, ray-cast with numpy using the VLP-16 geometry (16 rings
from -15 deg to +15 deg every 2 deg, 0.2 deg azimuth steps, points timed across the
0.1 s sweep). The sensor moves during the sweep, so raw scans are skewed exactly as a
spinning lidar's are. IMU samples (FLU specific force, +g on z at rest) come from the
analytic derivatives of the same trajectory, with white noise and a constant bias.
The lidar frame is the body frame (identity extrinsic).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from estimation.types import LIDAR_POINT_DTYPE, ImuSample, LidarScan

GRAVITY = 9.81
RING_ELEVATIONS_DEG = np.arange(-15.0, 16.0, 2.0)
SWEEP_S = 0.1
SENSOR_HEIGHT_M = 0.6

#: Boxes as (min corner, max corner); cylinders as (cx, cy, radius, height).
ROOM_MIN = np.array([-9.0, -7.0, 0.0])
ROOM_MAX = np.array([9.0, 7.0, 3.0])
BOXES = (
    (np.array([2.0, 2.0, 0.0]), np.array([3.0, 3.5, 1.2])),
    (np.array([-4.0, -4.0, 0.0]), np.array([-2.5, -3.0, 2.0])),
    (np.array([5.0, -3.0, 0.0]), np.array([6.0, -1.0, 0.8])),
    (np.array([-6.5, 3.0, 0.0]), np.array([-5.5, 4.5, 1.5])),
)
CYLINDERS = ((0.0, 3.5, 0.3, 3.0), (1.5, -3.0, 0.4, 3.0), (-3.0, 1.8, 0.25, 3.0))


def _slab_hits(o: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray, inside: bool):
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - o) / d
        t2 = (hi - o) / d
    if inside:  # exit distance of the room box
        return np.nanmin(np.where(np.isnan(np.maximum(t1, t2)), np.inf, np.maximum(t1, t2)), axis=1)
    tmin = np.nanmax(np.minimum(t1, t2), axis=1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=1)
    return np.where((tmax >= tmin) & (tmin > 0.0), tmin, np.inf)


def _cylinder_hits(o: np.ndarray, d: np.ndarray, cyl: tuple[float, float, float, float]):
    cx, cy, r, h = cyl
    ox, oy = o[:, 0] - cx, o[:, 1] - cy
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    b = 2.0 * (ox * d[:, 0] + oy * d[:, 1])
    c = ox**2 + oy**2 - r**2
    disc = b**2 - 4.0 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b - np.sqrt(disc)) / (2.0 * a)
    z = o[:, 2] + t * d[:, 2]
    ok = (disc >= 0.0) & (t > 0.0) & (z >= 0.0) & (z <= h)
    return np.where(ok, t, np.inf)


def raycast(origins: np.ndarray, directions: np.ndarray, max_range: float = 100.0) -> np.ndarray:
    """Range along each unit direction to the first surface (``inf`` beyond ``max_range``)."""
    t = _slab_hits(origins, directions, ROOM_MIN, ROOM_MAX, inside=True)
    for lo, hi in BOXES:
        t = np.minimum(t, _slab_hits(origins, directions, lo, hi, inside=False))
    for cyl in CYLINDERS:
        t = np.minimum(t, _cylinder_hits(origins, directions, cyl))
    return np.where(t <= max_range, t, np.inf)


@dataclass(frozen=True)
class Trajectory:
    """Planar smooth trajectory: x = x0 + v t, y = y0 + A sin(w t), yaw = heading."""

    x0: float = -3.0
    y0: float = 0.0
    speed: float = 1.0
    amp: float = 0.8
    omega: float = 0.7

    def position(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        return np.stack(
            [
                self.x0 + self.speed * t,
                self.y0 + self.amp * np.sin(self.omega * t),
                np.full_like(t, SENSOR_HEIGHT_M),
            ],
            axis=-1,
        )

    def _derivs(self, t: np.ndarray):
        vx = np.full_like(t, self.speed)
        vy = self.amp * self.omega * np.cos(self.omega * t)
        ax = np.zeros_like(t)
        ay = -self.amp * self.omega**2 * np.sin(self.omega * t)
        jy = -self.amp * self.omega**3 * np.cos(self.omega * t)
        return vx, vy, ax, ay, jy

    def yaw(self, t: np.ndarray) -> np.ndarray:
        vx, vy, *_ = self._derivs(np.asarray(t, dtype=float))
        return np.arctan2(vy, vx)

    def velocity(self, t: np.ndarray) -> np.ndarray:
        vx, vy, *_ = self._derivs(np.asarray(t, dtype=float))
        return np.stack([vx, vy, np.zeros_like(vx)], axis=-1)

    def yaw_rate(self, t: np.ndarray) -> np.ndarray:
        vx, vy, ax, ay, _ = self._derivs(np.asarray(t, dtype=float))
        return (vx * ay - vy * ax) / (vx**2 + vy**2)

    def specific_force_body(self, t: np.ndarray) -> np.ndarray:
        """Accelerometer truth in FLU: R(yaw)ᵀ (a_world + g e_z)."""
        t = np.asarray(t, dtype=float)
        _, _, ax, ay, _ = self._derivs(t)
        yaw = self.yaw(t)
        c, s = np.cos(yaw), np.sin(yaw)
        return np.stack([c * ax + s * ay, -s * ax + c * ay, np.full_like(t, GRAVITY)], axis=-1)


def _rot_z(yaw: np.ndarray) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.zeros((*np.shape(yaw), 3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1] = c, -s, s, c
    R[..., 2, 2] = 1.0
    return R


def make_scan(
    traj: Trajectory,
    stamp: float,
    rng: np.random.Generator,
    azimuth_step_deg: float = 0.2,
    range_noise_m: float = 0.01,
) -> LidarScan:
    """One skewed VLP-16 sweep starting at ``stamp``: each point is in the body frame
    at its own firing time, as a real spinning sensor reports it."""
    az = np.deg2rad(np.arange(0.0, 360.0, azimuth_step_deg))
    el = np.deg2rad(RING_ELEVATIONS_DEG)
    n_az = az.size
    times = np.repeat(np.arange(n_az) * (SWEEP_S / n_az), el.size)
    rings = np.tile(np.arange(el.size, dtype=np.uint16), n_az)
    az_all = np.repeat(az, el.size)
    el_all = np.tile(el, n_az)
    d_body = np.stack(
        [np.cos(el_all) * np.cos(az_all), np.cos(el_all) * np.sin(az_all), np.sin(el_all)], axis=-1
    )
    R = _rot_z(traj.yaw(stamp + times))
    origins = traj.position(stamp + times)
    d_world = np.einsum("nij,nj->ni", R, d_body)
    rng_m = raycast(origins, d_world, max_range=100.0)
    ok = np.isfinite(rng_m) & (rng_m > 0.5)
    rng_m = rng_m[ok] + rng.normal(0.0, range_noise_m, int(ok.sum()))
    pts = d_body[ok] * rng_m[:, None]
    out = np.zeros(pts.shape[0], dtype=LIDAR_POINT_DTYPE)
    out["x"], out["y"], out["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
    out["intensity"] = 50.0
    out["ring"] = rings[ok]
    out["time"] = times[ok]
    return LidarScan(stamp=stamp, points=out)


@dataclass(frozen=True)
class ImuNoise:
    gyro_sigma: float = 0.002  # rad/s per sample at 200 Hz
    accel_sigma: float = 0.02  # m/s^2 per sample
    gyro_bias: tuple[float, float, float] = (0.001, -0.002, 0.0015)
    accel_bias: tuple[float, float, float] = (0.02, -0.01, 0.015)


def make_imu(
    traj: Trajectory,
    t0: float,
    t1: float,
    rng: np.random.Generator,
    rate: float = 200.0,
    noise: ImuNoise = ImuNoise(),
) -> list[ImuSample]:
    """IMU samples at ``rate`` over [t0, t1) with white noise and constant biases."""
    stamps = t0 + np.arange(round((t1 - t0) * rate)) / rate
    f = traj.specific_force_body(stamps) + np.asarray(noise.accel_bias)
    f += rng.normal(0.0, noise.accel_sigma, f.shape)
    w = np.zeros_like(f)
    w[:, 2] = traj.yaw_rate(stamps)
    w += np.asarray(noise.gyro_bias) + rng.normal(0.0, noise.gyro_sigma, w.shape)
    return [ImuSample(float(s), w[i], f[i]) for i, s in enumerate(stamps)]


def truth_pose(traj: Trajectory, t: float) -> tuple[np.ndarray, float]:
    """True position (3,) and yaw at ``t``."""
    return traj.position(np.array(t)), float(traj.yaw(np.array(t)))


def measurement_stream(
    traj: Trajectory,
    duration: float,
    seed: int,
    azimuth_step_deg: float = 0.2,
    scan_rate: float = 10.0,
) -> list:
    """IMU samples and scans over [0, duration], merged in stamp order.

    A scan is emitted at the end of its sweep (stamp + 0.1 s), as a driver would.
    """
    rng = np.random.default_rng(seed)
    imu = make_imu(traj, 0.0, duration + SWEEP_S, rng)
    events: list[tuple[float, int, object]] = [(s.stamp, 0, s) for s in imu]
    for k in range(int(duration * scan_rate)):
        stamp = k / scan_rate
        scan = make_scan(traj, stamp, rng, azimuth_step_deg)
        events.append((stamp + SWEEP_S, 1, scan))
    events.sort(key=lambda e: (e[0], e[1]))
    return [e[2] for e in events]
