"""Conversions between the stack's values and ROS 1 (genpy) messages.

Import only after ``bridge.ros1.ros1_path.enable_ros1()``. Layouts follow
hardware-protocols.md §8 (velodyne XYZIRT, as LIO-SAM's ``imageProjection.cpp`` reads it)
and ros-zenoh-integration.md §2.1 (GPS as ``nav_msgs/Odometry``).
"""

from __future__ import annotations

import numpy as np
import rospy
from geometry_msgs.msg import PoseStamped, Quaternion
from nav_msgs.msg import Odometry, Path
from sensor_msgs.msg import Imu, PointCloud2, PointField

from estimation.types import LIDAR_POINT_DTYPE, FloatArray, ImuSample, LidarScan, PoseEstimate

#: velodyne_pointcloud XYZIRT: (name, offset, PointField datatype); point_step 22, packed.
XYZIRT_FIELDS = (
    ("x", 0, PointField.FLOAT32),
    ("y", 4, PointField.FLOAT32),
    ("z", 8, PointField.FLOAT32),
    ("intensity", 12, PointField.FLOAT32),
    ("ring", 16, PointField.UINT16),
    ("time", 18, PointField.FLOAT32),
)
XYZIRT_POINT_STEP = 22
#: Variance used for components a message must carry but the stack does not know.
UNKNOWN_VARIANCE = 1e6

assert LIDAR_POINT_DTYPE.itemsize == XYZIRT_POINT_STEP


def ros_time(stamp: float) -> rospy.Time:
    return rospy.Time.from_sec(float(stamp))


def cloud_from_scan(scan: LidarScan, frame_id: str) -> tuple[PointCloud2, int]:
    """A dense XYZIRT cloud of ``scan`` and the number of non-finite points removed.

    LIO-SAM shuts down on ``is_dense == false`` (§8), so NaN/inf points are dropped.
    """
    points = scan.points
    finite = np.isfinite(points["x"]) & np.isfinite(points["y"]) & np.isfinite(points["z"])
    finite &= np.isfinite(points["intensity"]) & np.isfinite(points["time"])
    kept = np.ascontiguousarray(points[finite])
    msg = PointCloud2()
    msg.header.stamp = ros_time(scan.stamp)
    msg.header.frame_id = frame_id
    msg.height = 1
    msg.width = int(kept.size)
    msg.fields = [PointField(name, offset, dtype, 1) for name, offset, dtype in XYZIRT_FIELDS]
    msg.is_bigendian = False
    msg.point_step = XYZIRT_POINT_STEP
    msg.row_step = XYZIRT_POINT_STEP * msg.width
    msg.data = kept.astype(LIDAR_POINT_DTYPE.newbyteorder("<")).tobytes()
    msg.is_dense = True
    return msg, int(points.size - kept.size)


def _covariance9(matrix: FloatArray | None) -> list[float]:
    """sensor_msgs/Imu convention: all zeros means "covariance unknown"."""
    return [0.0] * 9 if matrix is None else [float(v) for v in np.asarray(matrix).reshape(9)]


def imu_message(sample: ImuSample, frame_id: str) -> Imu:
    """A 9-axis ``sensor_msgs/Imu``; LIO-SAM needs the orientation (§2.1), so it is required."""
    if sample.orientation_xyzw is None:
        raise ValueError("LIO-SAM needs IMU orientation (9-axis); this sample has none")
    msg = Imu()
    msg.header.stamp = ros_time(sample.stamp)
    msg.header.frame_id = frame_id
    x, y, z, w = (float(v) for v in sample.orientation_xyzw)
    msg.orientation = Quaternion(x, y, z, w)
    msg.orientation_covariance = _covariance9(sample.orientation_covariance)
    wx, wy, wz = (float(v) for v in sample.angular_velocity)
    msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = wx, wy, wz
    msg.angular_velocity_covariance = _covariance9(sample.angular_velocity_covariance)
    ax, ay, az = (float(v) for v in sample.linear_acceleration)
    msg.linear_acceleration.x, msg.linear_acceleration.y = ax, ay
    msg.linear_acceleration.z = az
    msg.linear_acceleration_covariance = _covariance9(sample.linear_acceleration_covariance)
    return msg


def gps_odometry(
    stamp: float, position: FloatArray, covariance: FloatArray, frame_id: str, child: str
) -> Odometry:
    """``odometry/gps`` as navsat_transform_node emits it: ENU position, 3x3 covariance in
    ``pose.covariance`` rows/cols 0-2 (LIO-SAM reads [0], [7], [14]); rotation unknown."""
    msg = Odometry()
    msg.header.stamp = ros_time(stamp)
    msg.header.frame_id = frame_id
    msg.child_frame_id = child
    msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = (
        float(v) for v in position
    )
    msg.pose.pose.orientation.w = 1.0
    cov = np.diag([0.0, 0.0, 0.0, UNKNOWN_VARIANCE, UNKNOWN_VARIANCE, UNKNOWN_VARIANCE])
    cov[:3, :3] = covariance
    msg.pose.covariance = [float(v) for v in cov.reshape(36)]
    return msg


def pose_from_stamped(stamp: float, pose: object) -> PoseEstimate:
    """A ``PoseEstimate`` from a geometry_msgs/Pose."""
    p, q = pose.position, pose.orientation  # type: ignore[attr-defined]
    return PoseEstimate(
        stamp, np.array([p.x, p.y, p.z]), np.array([q.x, q.y, q.z, q.w], dtype=np.float64)
    )


def pose_from_odometry(msg: Odometry) -> PoseEstimate:
    return pose_from_stamped(msg.header.stamp.to_sec(), msg.pose.pose)


def keyframes_from_path(msg: Path) -> list[PoseEstimate]:
    """Keyframe poses of ``lio_sam/mapping/path`` (one PoseStamped per keyframe)."""
    return [pose_from_stamped(p.header.stamp.to_sec(), p.pose) for p in msg.poses]


def path_message(poses: list[PoseEstimate], frame_id: str) -> Path:
    msg = Path()
    msg.header.frame_id = frame_id
    if poses:
        msg.header.stamp = ros_time(poses[-1].stamp)
    for pose in poses:
        stamped = PoseStamped()
        stamped.header.stamp = ros_time(pose.stamp)
        stamped.header.frame_id = frame_id
        stamped.pose.position.x, stamped.pose.position.y, stamped.pose.position.z = (
            float(v) for v in pose.position
        )
        x, y, z, w = (float(v) for v in pose.orientation_xyzw)
        stamped.pose.orientation = Quaternion(x, y, z, w)
        msg.poses.append(stamped)
    return msg
