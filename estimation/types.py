"""Measurement and estimate value types that flow between the layers (DESIGN.md section 3).

All values are immutable, in SI units and REP-103 frames: ENU world, FLU body.
Stamps are seconds on the stack's clock (system time on the robot, sim time in
emulation); nothing in ``estimation`` reads a clock itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

#: Point layout of a ``LidarScan``: REP-103 body axes (x forward, y left, z up),
#: intensity, laser ring (0 = lowest elevation) and time relative to scan start (s).
LIDAR_POINT_DTYPE = np.dtype(
    [
        ("x", np.float32),
        ("y", np.float32),
        ("z", np.float32),
        ("intensity", np.float32),
        ("ring", np.uint16),
        ("time", np.float32),
    ]
)

#: Planar world position (X, Y) per pose variable, as in the paper's eq. 9.
POSITION_DIM = 2


def _frozen_array(values: Any, shape: tuple[int, ...], what: str) -> FloatArray:
    array = np.array(values, dtype=np.float64)
    if array.shape != shape:
        raise ValueError(f"{what} must have shape {shape}, got {array.shape}")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, slots=True)
class WheelOdometry:
    """Wheel-encoder odometry of a skid-steer base.

    ``left_travel_m``/``right_travel_m`` are cumulative wheel travel per side since
    the driver started (mean of the side's wheels); ``v``/``omega`` are the body
    linear (m/s, +x forward) and angular (rad/s, +z up) velocities derived from the
    wheel speeds with the base's kinematics.
    """

    stamp: float
    left_travel_m: float
    right_travel_m: float
    v: float
    omega: float


@dataclass(frozen=True, slots=True, eq=False)
class ImuSample:
    """One IMU sample in the FLU body frame.

    ``orientation_xyzw`` is the attitude of the body in ENU (unit quaternion), or
    ``None`` when the device gives none. Covariances are 3x3 or ``None`` (unknown).
    """

    stamp: float
    angular_velocity: FloatArray
    linear_acceleration: FloatArray
    orientation_xyzw: FloatArray | None = None
    angular_velocity_covariance: FloatArray | None = None
    linear_acceleration_covariance: FloatArray | None = None
    orientation_covariance: FloatArray | None = None


@dataclass(frozen=True, slots=True, eq=False)
class GpsFix:
    """A GNSS fix: WGS-84 geodetic position and its ENU covariance (m^2, 3x3; all NaN = unknown)."""

    stamp: float
    latitude_deg: float
    longitude_deg: float
    altitude_m: float
    position_covariance: FloatArray
    fix_type: int = 3
    satellites: int = 0


@dataclass(frozen=True, slots=True, eq=False)
class LidarScan:
    """One full lidar revolution: points in ``LIDAR_POINT_DTYPE`` layout.

    ``stamp`` is the time of the first point; each point's ``time`` is relative to
    it, so a SLAM engine can deskew with its own motion estimate.
    """

    stamp: float
    points: np.ndarray
    frame_id: str = "velodyne"

    def __post_init__(self) -> None:
        if self.points.dtype != LIDAR_POINT_DTYPE:
            raise ValueError(
                f"LidarScan points must use LIDAR_POINT_DTYPE, got {self.points.dtype}"
            )


@dataclass(frozen=True, slots=True, eq=False)
class TargetDetection:
    """A detection of a target by a robot (paper eq. 9).

    ``relative_position`` is robot position minus target position, in the
    world-aligned frame, and ``covariance`` is its 2x2 noise covariance R.
    """

    stamp: float
    target_id: str
    relative_position: FloatArray
    covariance: FloatArray

    @staticmethod
    def create(
        stamp: float, target_id: str, relative_position: Any, covariance: Any
    ) -> TargetDetection:
        """Build a validated detection (shape, finite values, symmetric PD covariance)."""
        z = _frozen_array(relative_position, (2,), "relative_position")
        R = _frozen_array(covariance, (2, 2), "covariance")
        if not (np.all(np.isfinite(z)) and np.all(np.isfinite(R))):
            raise ValueError("detection values must be finite")
        if not np.allclose(R, R.T, atol=1e-12) or np.linalg.eigvalsh(R).min() <= 0.0:
            raise ValueError("detection covariance must be symmetric positive definite")
        if not target_id:
            raise ValueError("target_id must be non-empty")
        return TargetDetection(float(stamp), target_id, z, R)


@dataclass(frozen=True, slots=True, eq=False)
class PoseFactor:
    """Information over a robot's planar world positions at a set of stamps.

    The joint is ordered by ``stamps``, ``POSITION_DIM`` entries per stamp; the
    canonical form is ``p(x) ∝ exp(-1/2 xᵀ Λ x + ηᵀ x)``. The SLAM engine returns
    its pose marginal in this form (``pose_marginal``) and the tracking module sends
    its new pose information back in it (``add_pose_factor``).
    ``metadata`` carries provenance, e.g. that a covariance is approximated.
    """

    stamps: tuple[float, ...]
    information: FloatArray
    information_vector: FloatArray
    metadata: dict[str, str] = field(default_factory=dict)

    @property
    def dim(self) -> int:
        return POSITION_DIM * len(self.stamps)


#: Index order of ``PoseEstimate.covariance``: nav_msgs/Odometry ``pose.covariance``
#: (ROS REP-103 world frame): position x, y, z, then rotation about world x, y, z.
POSE_COVARIANCE_ORDER = ("x", "y", "z", "rx", "ry", "rz")


@dataclass(frozen=True, slots=True, eq=False)
class PoseEstimate:
    """A SLAM engine's estimate of the robot's pose at a stamp (ENU world, FLU body).

    ``covariance`` is the 6x6 pose covariance in the world frame (ENU), in the order
    of :data:`POSE_COVARIANCE_ORDER` as nav_msgs/Odometry ``pose.covariance`` wants it
    (row-major flattening gives the ROS array), or ``None`` when the engine gives none.
    Each engine's ``pose`` documents what exactly its covariance describes.
    """

    stamp: float
    position: FloatArray
    orientation_xyzw: FloatArray
    covariance: FloatArray | None = None


Measurement = WheelOdometry | ImuSample | GpsFix | LidarScan | TargetDetection
