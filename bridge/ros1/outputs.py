"""The stack's outputs into ROS 1, for legacy tools (rviz, rostopic, rosbag on Noetic).

Same topics and mappings as the ROS 2 node (``bridge.ros2.publisher`` and
``bridge.ros2.messages`` docstrings), as genpy messages over TCPROS. Debian ships
``tf2_msgs``, so TF map -> odom -> base_link (REP-105) is published here.
Import after ``bridge.ros1.ros1_path.enable_ros1()``; needs ``rospy.init_node`` done.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import rospy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Odometry, Path
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import Marker, MarkerArray

from bridge.ros1.messages import UNKNOWN_VARIANCE, path_message, ros_time
from bridge.ros2.geometry import ellipse_axes, pose_covariance, rep105_transforms
from estimation.types import FloatArray, PoseEstimate

TARGET_RGBA = (1.0, 0.4, 0.0, 0.6)


def _cov6(planar: FloatArray | None) -> list[float]:
    cov = np.diag([UNKNOWN_VARIANCE] * 6)
    if planar is not None:
        cov[:2, :2] = planar
    return [float(v) for v in cov.reshape(36)]


def _transform(
    stamp: float, parent: str, child: str, t: FloatArray, q: FloatArray
) -> TransformStamped:
    msg = TransformStamped()
    msg.header.stamp, msg.header.frame_id, msg.child_frame_id = ros_time(stamp), parent, child
    tr, rot = msg.transform.translation, msg.transform.rotation
    tr.x, tr.y, tr.z = (float(v) for v in t)
    rot.x, rot.y, rot.z, rot.w = (float(v) for v in q)
    return msg


class Ros1Outputs:
    """Publishers under ``/<namespace>/`` plus the global ``/tf`` and ``/diagnostics``."""

    def __init__(
        self, namespace: str, map_frame: str = "map", odom_frame: str = "odom",
        base_frame: str = "base_link",
    ) -> None:  # fmt: skip
        ns = namespace.strip("/")
        self.namespace = ns
        self.map, self.odom, self.base = map_frame, odom_frame, base_frame
        self._pose = rospy.Publisher(f"/{ns}/slam/odometry", Odometry, queue_size=10)
        self._path = rospy.Publisher(f"/{ns}/slam/path", Path, queue_size=2)
        self._targets = rospy.Publisher(f"/{ns}/targets/estimates", Odometry, queue_size=20)
        self._markers = rospy.Publisher(f"/{ns}/targets/markers", MarkerArray, queue_size=5)
        self._tf = rospy.Publisher("/tf", TFMessage, queue_size=20)
        self._diag = rospy.Publisher("/diagnostics", DiagnosticArray, queue_size=5)
        self._marker_ids: dict[str, int] = {}

    def publish_pose(
        self, pose: PoseEstimate, planar_covariance: FloatArray | None = None,
        odom_pose: PoseEstimate | None = None,
    ) -> None:  # fmt: skip
        msg = Odometry()
        msg.header.stamp, msg.header.frame_id = ros_time(pose.stamp), self.map
        msg.child_frame_id = self.base
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        p.x, p.y, p.z = (float(v) for v in pose.position)
        q.x, q.y, q.z, q.w = (float(v) for v in pose.orientation_xyzw)
        cov = pose_covariance(pose, planar_covariance, UNKNOWN_VARIANCE)  # full 6x6 if given
        msg.pose.covariance = [float(v) for v in cov.reshape(36)]
        msg.twist.covariance = _cov6(None)
        self._pose.publish(msg)
        (t_mo, q_mo), (t_ob, q_ob) = rep105_transforms(pose, odom_pose)
        self._tf.publish(
            TFMessage(
                [
                    _transform(pose.stamp, self.map, self.odom, t_mo, q_mo),
                    _transform(pose.stamp, self.odom, self.base, t_ob, q_ob),
                ]
            )
        )

    def publish_path(self, poses: Sequence[PoseEstimate]) -> None:
        self._path.publish(path_message(list(poses), self.map))

    def publish_targets(
        self, stamp: float, estimates: Mapping[str, tuple[FloatArray, FloatArray]]
    ) -> None:
        """Target id -> (state [X, Ẋ, Y, Ẏ], 4x4 covariance) as Odometry and ellipses."""
        array = MarkerArray()
        for target_id, (state, cov) in estimates.items():
            P = np.asarray(cov, dtype=np.float64)
            msg = Odometry()
            msg.header.stamp, msg.header.frame_id = ros_time(stamp), self.map
            msg.child_frame_id = target_id
            msg.pose.pose.position.x, msg.pose.pose.position.y = float(state[0]), float(state[2])
            msg.pose.pose.orientation.w = 1.0
            msg.twist.twist.linear.x, msg.twist.twist.linear.y = float(state[1]), float(state[3])
            msg.pose.covariance = _cov6(P[np.ix_([0, 2], [0, 2])])
            msg.twist.covariance = _cov6(P[np.ix_([1, 3], [1, 3])])
            self._targets.publish(msg)
            major, minor, yaw = ellipse_axes(P[np.ix_([0, 2], [0, 2])])
            m = Marker()
            m.header = msg.header
            m.ns, m.type, m.action = "targets", Marker.CYLINDER, Marker.ADD
            m.id = self._marker_ids.setdefault(target_id, len(self._marker_ids))
            m.pose.position.x, m.pose.position.y = float(state[0]), float(state[2])
            m.pose.orientation.z, m.pose.orientation.w = np.sin(yaw / 2), np.cos(yaw / 2)
            m.scale.x, m.scale.y, m.scale.z = major, minor, 0.05
            m.color.r, m.color.g, m.color.b, m.color.a = TARGET_RGBA
            array.markers.append(m)
        self._markers.publish(array)

    def publish_health(self, stamp: float, components: Mapping[str, Mapping[str, object]]) -> None:
        """One DiagnosticStatus per component (``level`` 0-3 and ``message`` keys optional)."""
        msg = DiagnosticArray()
        msg.header.stamp = ros_time(stamp)
        for name, values in components.items():
            status = DiagnosticStatus()
            status.level = int(values.get("level", 0))  # type: ignore[call-overload]
            status.name, status.hardware_id = f"{self.namespace}/{name}", self.namespace
            status.message = str(values.get("message", ""))
            status.values = [
                KeyValue(str(k), str(v)) for k, v in values.items() if k not in ("level", "message")
            ]
            msg.status.append(status)
        self._diag.publish(msg)

    def close(self) -> None:
        for pub in (self._pose, self._path, self._targets, self._markers, self._tf, self._diag):
            pub.unregister()
