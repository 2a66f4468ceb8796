"""Poses and pose covariances for publishing: GTSAM body tangent → world frame, ROS order.

``PoseEstimate.covariance`` (estimation/types.py) is 6x6 in the world frame (ENU) in
nav_msgs/Odometry ``pose.covariance`` order: position x, y, z, then rotation about
world x, y, z. GTSAM's pose tangents are body-frame perturbations (the convention
position_factors.py describes):

- Pose3 ``retract(ξ)``, ξ = (ω, v): R' = R Exp(ω) = Exp(R ω) R and t' = t + R v, so
  the world perturbation (δt, δθ) = (R v, R ω): J = [[0, R], [R, 0]];
- Pose2 ``retract(ξ)``, ξ = (v_x, v_y, ω): δ(x, y) = R₂ (v_x, v_y), δyaw = ω (rotation
  about world z). A planar engine does not estimate z, roll and pitch: they get
  :data:`UNOBSERVED_VARIANCE` and no correlation.

Σ_world = J Σ_tangent Jᵀ (first order, exact for the linearized marginals iSAM2
reports). Engines without orientation (the linear testbed) publish their planar
position covariance with :func:`planar_position_covariance`. GTSAM is needed only
for the poses passed in, so the linear testbed can use this module without it.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from estimation.types import FloatArray, PoseEstimate

if TYPE_CHECKING:
    import gtsam

#: Variance (m², rad²) published for pose components an engine does not estimate (z,
#: roll and pitch of a planar engine): "unknown" to a consumer, per the nav_msgs
#: convention of a large diagonal value, and still a finite PSD matrix.
UNOBSERVED_VARIANCE = 1.0e6

_PLANAR = (0, 1, 5)  # x, y, rotation about z in the ROS order


def pose3_world_covariance(pose: gtsam.Pose3, tangent_covariance: npt.ArrayLike) -> FloatArray:
    """World (x, y, z, rx, ry, rz) covariance of a Pose3 from its GTSAM tangent covariance."""
    S = np.asarray(tangent_covariance, dtype=np.float64)
    if S.shape != (6, 6):
        raise ValueError(f"Pose3 tangent covariance must be 6x6, got {S.shape}")
    R = pose.rotation().matrix()
    J = np.zeros((6, 6))
    J[:3, 3:] = R  # translation from v
    J[3:, :3] = R  # rotation from ω
    return _frozen_symmetric(J @ S @ J.T)


def pose2_world_covariance(pose: gtsam.Pose2, tangent_covariance: npt.ArrayLike) -> FloatArray:
    """World 6x6 covariance of a Pose2: x, y, yaw from its tangent covariance, z, roll and
    pitch :data:`UNOBSERVED_VARIANCE` (uncorrelated)."""
    S = np.asarray(tangent_covariance, dtype=np.float64)
    if S.shape != (3, 3):
        raise ValueError(f"Pose2 tangent covariance must be 3x3, got {S.shape}")
    J = np.eye(3)
    J[:2, :2] = pose.rotation().matrix()
    out = np.diag(np.full(6, UNOBSERVED_VARIANCE))
    out[np.ix_(_PLANAR, _PLANAR)] = J @ S @ J.T
    return _frozen_symmetric(out)


def planar_position_covariance(position_covariance: npt.ArrayLike) -> FloatArray:
    """World 6x6 covariance with the given 2x2 (x, y) block; every other component
    (z, all rotations) :data:`UNOBSERVED_VARIANCE`, uncorrelated."""
    P = np.asarray(position_covariance, dtype=np.float64)
    if P.shape != (2, 2):
        raise ValueError(f"planar position covariance must be 2x2, got {P.shape}")
    out = np.diag(np.full(6, UNOBSERVED_VARIANCE))
    out[:2, :2] = P
    return _frozen_symmetric(out)


def compose_pose2_covariance(
    start_covariance: npt.ArrayLike, delta: gtsam.Pose2, delta_covariance: npt.ArrayLike
) -> FloatArray:
    """Tangent covariance of ``start ∘ delta`` with independent errors:
    Ad(δ⁻¹) Σ_start Ad(δ⁻¹)ᵀ + Σ_δ (as wheel_gps_motion.PlanarMotionLog composes steps)."""
    ad = delta.inverse().AdjointMap()
    S = np.asarray(start_covariance, dtype=np.float64)
    return np.asarray(ad @ S @ ad.T + np.asarray(delta_covariance, dtype=np.float64))


def _frozen_symmetric(cov: FloatArray) -> FloatArray:
    out = 0.5 * (cov + cov.T)
    out.setflags(write=False)
    return out


def pose3_estimate(
    stamp: float, pose: gtsam.Pose3, covariance: FloatArray | None = None
) -> PoseEstimate:
    """A ``PoseEstimate`` of a Pose3 (quaternion x, y, z, w)."""
    xyzw = Rotation.from_matrix(pose.rotation().matrix()).as_quat()
    position = np.asarray(pose.translation(), dtype=float)
    return PoseEstimate(float(stamp), position, xyzw, covariance)


def pose2_estimate(
    stamp: float, pose: gtsam.Pose2, covariance: FloatArray | None = None
) -> PoseEstimate:
    """A read-only ``PoseEstimate`` of a Pose2 (z = 0, rotation about z only)."""
    half = 0.5 * pose.theta()
    position = np.array([pose.x(), pose.y(), 0.0])
    orientation = np.array([0.0, 0.0, math.sin(half), math.cos(half)])
    position.setflags(write=False)
    orientation.setflags(write=False)
    return PoseEstimate(stamp, position, orientation, covariance)


def yaw_of_quaternion(q: npt.ArrayLike) -> float:
    """Rotation about z (rad) of a unit quaternion (x, y, z, w)."""
    x, y, z, w = (float(v) for v in np.asarray(q).reshape(4))
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
