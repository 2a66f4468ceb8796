"""Configuration of the wheel-GPS engine (estimation/slam/wheel_gps.py)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from estimation.geodesy import LocalTangentPlane
from estimation.slam.wheel_gps_motion import WheelNoise

#: χ²₂ quantile 0.999: the default GPS gate.
CHI2_2DOF_999 = 13.815510557964274


@dataclass(frozen=True)
class WheelGpsConfig:
    """Parameters of :class:`WheelGpsEngine` (units: m, rad, s)."""

    datum: LocalTangentPlane
    initial_pose: tuple[float, float, float] | None = None
    initial_sigma: tuple[float, float] = (0.1, 0.05)  # (xy m, yaw rad)
    unknown_yaw_sigma: float = math.pi
    noise: WheelNoise = field(default_factory=WheelNoise)
    imu_gap_s: float = 0.05
    use_imu_attitude: bool = False
    attitude_interval_s: float = 1.0
    default_attitude_sigma: float = 0.05
    gps_gate_chi2: float = CHI2_2DOF_999
    gps_reacquire_after: int = 30
    gps_min_fix_type: int = 2
    gps_outage_s: float = 2.0
    max_keyframe_gap_s: float = 0.5
    #: With ``initial_pose``: odometry time (s) the start waits for a GPS fix that may
    #: reject the configured position (a restart, estimation/slam/start_position.py);
    #: GPS at 1 Hz delivers one within this. Without a fix by then: the configured pose.
    start_gps_wait_s: float = 1.5
    stamp_tolerance: float = 1e-6
    #: Sliding window (s): the graph keeps the pose nodes of the last ``window_s`` (plus
    #: up to ``window_step_s`` before it slides); older ones are marginalized out
    #: (``PoseChain.forget_before``), so memory and per-update cost stay bounded on a
    #: long run. ``None``: keep every node (a full smoother, for the reference).
    window_s: float | None = 30.0
    window_step_s: float = 10.0
    #: Factor k >= 1 on the covariance of every factor the engine builds from its own
    #: measurements and priors (motion, GPS, IMU yaw, the start prior); 1 = none.
    #: ``add_pose_factor`` information is added at face value and ``pose_marginal``
    #: returns the graph's marginal as it is, so the SLAM-tracking channel filter stays
    #: exact (wheel_gps.py "Noise inflation"). Explicit and measured, never hidden: on
    #: sim_hw emulated runs (wheel radius, track and slip differ from nominal,
    #: unmodelled gyro bias) the NEES of k = 1 is about 2.2x its dimension, k = 2 brings
    #: it inside the chi-square band (tests/slam/test_emulated_engines.py). Replaces
    #: ``marginal_inflation``, which scaled the reported marginal instead.
    noise_inflation: float = 1.0
