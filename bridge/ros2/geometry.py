"""Frame and covariance-ellipse geometry shared by the ROS 1 and ROS 2 outputs (pure numpy).

REP-105: map -> odom -> base_link; map -> odom carries the SLAM correction of the
continuous odometry. Ellipses: the 95 % region of a 2-D Gaussian, chi-square(2) = 5.991.
Pose covariances: 6x6 over ``estimation.types.POSE_COVARIANCE_ORDER`` (x, y, z, rotation
about world x, y, z), the nav_msgs/Odometry ``pose.covariance`` order of ROS 1 and ROS 2.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from estimation.types import FloatArray, PoseEstimate

ELLIPSE_CHI2 = 5.991


def ellipse_axes(covariance: FloatArray) -> tuple[float, float, float]:
    """(major diameter, minor diameter, yaw of the major axis) of the 95 % ellipse."""
    values, vectors = np.linalg.eigh(np.asarray(covariance, dtype=np.float64))
    values = np.clip(values, 0.0, None)
    yaw = math.atan2(vectors[1, 1], vectors[0, 1])
    major = 2.0 * math.sqrt(ELLIPSE_CHI2 * values[1])
    minor = 2.0 * math.sqrt(ELLIPSE_CHI2 * values[0])
    return major, minor, yaw


def pose_covariance(
    pose: PoseEstimate, planar: FloatArray | None, unknown_variance: float
) -> FloatArray:
    """The 6x6 covariance an Odometry message carries for ``pose``.

    ``pose.covariance`` (the engine's full 6x6, world frame) when the pose has one;
    otherwise ``unknown_variance`` on the diagonal with the 2x2 ``planar`` position
    covariance, if given, in rows/cols 0-1. ``ValueError`` for a covariance that is not
    a finite symmetric 6x6 (or 2x2) matrix.
    """
    if pose.covariance is not None:
        return _checked(pose.covariance, 6, "PoseEstimate.covariance")
    cov = np.diag([float(unknown_variance)] * 6)
    if planar is not None:
        cov[:2, :2] = _checked(planar, 2, "planar covariance")
    return cov


def _checked(matrix: FloatArray, n: int, what: str) -> FloatArray:
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape != (n, n):
        raise ValueError(f"{what} must be {n}x{n}, got shape {m.shape}")
    if not np.all(np.isfinite(m)):
        raise ValueError(f"{what} has non-finite entries")
    if not np.allclose(m, m.T, rtol=1e-9, atol=1e-12):
        raise ValueError(f"{what} is not symmetric")
    return m


def rep105_transforms(
    pose: PoseEstimate, odom_pose: PoseEstimate | None
) -> Sequence[tuple[FloatArray, FloatArray]]:
    """(map -> odom, odom -> base_link) as (translation, xyzw) pairs (REP-105).

    map -> odom = T_map_base · T_odom_base⁻¹, so that map -> odom -> base_link = the SLAM pose.
    """
    if odom_pose is None:
        identity = (np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))
        return identity, (pose.position, pose.orientation_xyzw)
    r_map = _rotation(pose.orientation_xyzw)
    r_odom = _rotation(odom_pose.orientation_xyzw)
    r = r_map @ r_odom.T
    t = pose.position - r @ odom_pose.position
    return (t, _quaternion(r)), (odom_pose.position, odom_pose.orientation_xyzw)


def _rotation(q: FloatArray) -> np.ndarray:
    x, y, z, w = (float(v) for v in q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _quaternion(r: np.ndarray) -> FloatArray:
    """xyzw of a rotation matrix (Shepperd's method, largest-diagonal branch)."""
    trace = float(np.trace(r))
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, s / 4]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
        q = [0.0, 0.0, 0.0, (r[k, j] - r[j, k]) / s]
        q[i], q[j], q[k] = s / 4, (r[j, i] + r[i, j]) / s, (r[k, i] + r[i, k]) / s
    out = np.array(q, dtype=np.float64)
    return out / np.linalg.norm(out)
