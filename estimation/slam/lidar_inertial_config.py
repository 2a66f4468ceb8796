"""Configuration and health counters of the lidar-inertial engine (lidar_inertial.py).

Defaults follow LIO-SAM where it has them (ros-zenoh-integration.md section 2:
keyframes every 1 m / 0.2 rad) and the measurements cited on each field otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from estimation.geodesy import LocalTangentPlane
from estimation.slam.imu_chain import ImuConfig, WheelConfig
from estimation.slam.lidar_registration import RegistrationConfig


@dataclass(frozen=True)
class LioConfig:
    """Configuration of :class:`LidarInertialEngine` (SI units, ENU world)."""

    imu: ImuConfig = field(default_factory=ImuConfig)
    registration: RegistrationConfig = field(default_factory=RegistrationConfig)
    wheel: WheelConfig = field(default_factory=WheelConfig)
    use_wheel: bool = True
    keyframe_distance: float = 1.0
    keyframe_angle: float = 0.2
    keyframe_interval: float = 1.0
    scan_resolution: float = 0.3
    min_range: float = 0.5
    max_range: float = 100.0
    min_scan_points: int = 300
    T_body_lidar: tuple[tuple[float, ...], ...] = tuple(map(tuple, np.eye(4)))
    initial_position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    initial_yaw: float = 0.0
    initial_position_sigma: float = 0.01
    initial_yaw_sigma: float = 0.01
    initial_tilt_sigma: float = 0.02
    initial_velocity_sigma: float = 2.0
    initial_accel_bias_sigma: float = 0.1
    initial_gyro_bias_sigma: float = 0.01
    datum: LocalTangentPlane | None = None
    gps_max_variance: float = 25.0
    gps_min_interval: float = 1.0
    gps_gate_chi2: float = 13.82
    #: consecutive gated-out fixes after which the next is taken (estimation/slam/gps_gate.py)
    gps_reacquire_after: int = 30
    #: With a datum: time (s) from the first scan the start waits for a GPS fix that may
    #: reject ``initial_position`` (a restart, estimation/slam/start_position.py)
    start_gps_wait: float = 1.5
    max_extrapolation: float = 0.5
    redeskew_velocity: float = 0.02
    #: Keyframe registration (deskew, map, GICP: keyframe_mapper.py) runs later, by
    #: whoever takes the jobs (``take_jobs`` / ``finish_job``; the field runtime uses a
    #: worker process, field/slam_worker.py), instead of inside ``ingest``
    defer_registration: bool = False
    use_imu_orientation: bool = True
    #: Factor k >= 1 on the covariance of every factor the engine builds from its own
    #: measurements and priors (IMU preintegration incl. the bias random walk, wheel,
    #: registration, GPS, the start priors); ``add_pose_factor`` information is added at
    #: face value and ``pose_marginal`` returns the graph's marginal as it is, so the
    #: SLAM-tracking channel filter stays exact (lidar_inertial.py "Noise inflation").
    #: Measured on sim_hw emulated runs: NEES ~2.3x its dimension at k = 1, inside the
    #: chi-square band at k = 2 (tests/slam/test_emulated_engines.py). Replaces
    #: ``marginal_inflation``, which scaled the reported marginal instead.
    noise_inflation: float = 1.0
    #: Sliding window (s): the graph keeps the states of the last ``window_s`` (plus up
    #: to ``window_step_s`` before it is slid, and any a keyframe job still needs);
    #: older ones are marginalized out (inertial_graph.py ``forget_before``), so memory
    #: and per-update cost stay bounded on a long run. ``None``: keep every state (a
    #: full smoother, as the centralized reference wants).
    window_s: float | None = 30.0
    window_step_s: float = 10.0


COUNTERS = (
    "scans",
    "keyframes",
    "keyframes_late",
    "scans_skipped",
    "scans_few_points",
    "scans_before_gps",
    "scans_out_of_order",
    "imu_samples",
    "imu_rejected",
    "wheel_rejected",
    "gps_used",
    "gps_rejected",
    "gps_gated_out",
    "gps_reacquired",
    "pose_factors",
    "rejected_measurements",
)
