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

from bridge.ros1.ros1_wire import ros1_time
from estimation.types import LIDAR_POINT_DTYPE, FloatArray, ImuSample, PoseEstimate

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
    """``rospy.Time.from_sec`` by ``ros1_wire.ros1_time`` (the adapter predicts the wire
    stamps LIO-SAM reads with the same function)."""
    return rospy.Time(*ros1_time(float(stamp)))


def cloud_message(stamp: float, points: np.ndarray, frame_id: str) -> PointCloud2:
    """A dense XYZIRT cloud of ``points`` (``LIDAR_POINT_DTYPE``, all finite).

    LIO-SAM shuts down on ``is_dense == false`` (§8): the adapter drops non-finite
    points first (``bridge.ros1.lio_sam.finite_points``).
    """
    msg = PointCloud2()
    msg.header.stamp = ros_time(stamp)
    msg.header.frame_id = frame_id
    msg.height = 1
    msg.width = int(points.size)
    msg.fields = [PointField(name, offset, dtype, 1) for name, offset, dtype in XYZIRT_FIELDS]
    msg.is_bigendian = False
    msg.point_step = XYZIRT_POINT_STEP
    msg.row_step = XYZIRT_POINT_STEP * msg.width
    msg.data = points.astype(LIDAR_POINT_DTYPE.newbyteorder("<")).tobytes()
    msg.is_dense = True
    return msg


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
