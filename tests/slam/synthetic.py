"""Deterministic synthetic measurement streams with known noise for the SLAM tests.

Truth: a skid-steer robot on smooth (v, ω) profiles integrated as exact arcs every
5 ms, plus lateral skid at every odometry step. Measurements follow exactly the noise
laws of ``estimation.slam.wheel_gps_motion.WheelNoise`` (so NEES tests check the
engine, not a model mismatch): wheel travel with variance k_ds²|ds| + q_ds dt per
step, lateral skid with k_lat²|ds| + q_lat dt, gyro white noise of density σ_g, GPS
fixes with white horizontal noise σ_gps converted to WGS-84 about the datum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import gtsam
import numpy as np

from estimation.geodesy import LocalTangentPlane
from estimation.slam.wheel_gps_motion import WheelNoise
from estimation.types import GpsFix, ImuSample, WheelOdometry

DATUM = LocalTangentPlane(47.3977, 8.5456, 488.0)
IMU_DT = 0.005
ODO_EVERY = 4  # 50 Hz odometry from the 200 Hz base step
TRACK_M = 0.98
GPS_OFFSET_S = 0.003  # GPS stamps do not coincide with odometry stamps


@dataclass
class SyntheticRun:
    measurements: list = field(default_factory=list)
    truth_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    truth: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def truth_at(self, t: float) -> np.ndarray:
        """Truth (x, y, yaw) at ``t`` (linear interpolation between 5 ms samples)."""
        x = np.interp(t, self.truth_t, self.truth[:, 0])
        y = np.interp(t, self.truth_t, self.truth[:, 1])
        yaw = np.interp(t, self.truth_t, np.unwrap(self.truth[:, 2]))
        return np.array([x, y, yaw])


def _in(t: float, window: tuple[float, float] | None) -> bool:
    return window is not None and window[0] <= t < window[1]


def make_run(
    seed: int,
    duration: float = 10.0,
    noise: WheelNoise | None = None,
    gps_sigma: float = 0.5,
    gps_rate_hz: float = 10.0,
    gps_outage: tuple[float, float] | None = None,
    imu_gap: tuple[float, float] | None = None,
    odometry_gap: tuple[float, float] | None = None,
    attitude_sigma: float | None = None,
    start: tuple[float, float, float] = (2.0, -1.0, 0.4),
    initial_sigma: tuple[float, float] = (0.1, 0.05),
) -> SyntheticRun:
    """A run from ``start``; ``initial_pose`` is ``start`` plus noise of
    ``initial_sigma`` (xy m, yaw rad), the prior an engine is given."""
    noise = noise or WheelNoise()
    rng = np.random.default_rng(seed)
    phase = rng.uniform(0, 2 * math.pi)
    pose = gtsam.Pose2(*start)
    travel = 0.0
    wheel_heading = 0.0
    sxy, syaw = initial_sigma
    run = SyntheticRun(initial_pose=(
        start[0] + rng.normal(0, sxy), start[1] + rng.normal(0, sxy),
        start[2] + rng.normal(0, syaw),
    ))
    times, truth = [0.0], [(pose.x(), pose.y(), pose.theta())]
    ds_step = 0.0
    gps_every = round(1.0 / (gps_rate_hz * IMU_DT))
    steps = round(duration / IMU_DT)
    run.measurements.append(WheelOdometry(0.0, 0.0, 0.0, 0.0, 0.0))
    for i in range(1, steps + 1):
        t = i * IMU_DT
        v = 1.0 + 0.3 * math.sin(0.2 * t + phase)
        omega = 0.35 * math.sin(0.15 * t + phase)
        pose = pose.compose(gtsam.Pose2.Expmap(np.array([v * IMU_DT, 0.0, omega * IMU_DT])))
        ds_step += v * IMU_DT
        if not _in(t, imu_gap):
            rate = omega + rng.normal(0.0, noise.gyro_density / math.sqrt(IMU_DT))
            attitude = None
            att_cov = None
            if attitude_sigma is not None:
                yaw = pose.theta() + rng.normal(0.0, attitude_sigma)
                attitude = np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])
                att_cov = np.diag([1e-4, 1e-4, attitude_sigma**2])
            run.measurements.append(ImuSample(
                t, np.array([0.0, 0.0, rate]), np.array([0.0, v * omega, 9.80665]),
                orientation_xyzw=attitude, orientation_covariance=att_cov,
            ))
        if i % ODO_EVERY == 0:
            dt = ODO_EVERY * IMU_DT
            lat = rng.normal(0.0, math.sqrt(noise.k_lat**2 * ds_step + noise.q_lat * dt))
            pose = pose.compose(gtsam.Pose2(0.0, lat, 0.0))
            travel += ds_step + rng.normal(0.0, math.sqrt(noise.k_ds**2 * ds_step
                                                         + noise.q_ds * dt))
            omega_meas = omega + rng.normal(0.0, 0.02)
            wheel_heading += omega_meas * dt
            ds_step = 0.0
            if not _in(t, odometry_gap):
                half = 0.5 * TRACK_M * wheel_heading
                run.measurements.append(
                    WheelOdometry(t, travel - half, travel + half, v, omega_meas)
                )
        times.append(t)
        truth.append((pose.x(), pose.y(), pose.theta()))
        if i % gps_every == 0 and not _in(t, gps_outage) and t + GPS_OFFSET_S <= duration:
            e, n = pose.x() + rng.normal(0, gps_sigma), pose.y() + rng.normal(0, gps_sigma)
            lat_deg, lon_deg, alt = DATUM.to_geodetic(np.array([e, n, 0.0]))
            run.measurements.append(GpsFix(
                t + GPS_OFFSET_S, float(lat_deg), float(lon_deg), float(alt),
                np.diag([gps_sigma**2, gps_sigma**2, 4 * gps_sigma**2]), fix_type=3,
                satellites=12,
            ))
    order = {ImuSample: 0, WheelOdometry: 1, GpsFix: 2}
    run.measurements.sort(key=lambda m: (m.stamp, order[type(m)]))
    run.truth_t = np.array(times)
    run.truth = np.array(truth)
    return run
