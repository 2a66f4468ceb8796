"""Pure conversions between the stack's values and ROS 2 Jazzy messages.

Mappings (REP-103 frames, REP-105 names; covariances row-major 6x6 over
``[x, y, z, rot_x, rot_y, rot_z]``):

- **SLAM pose** -> ``nav_msgs/Odometry``: ``header.frame_id`` = map (the stack's ENU
  world), ``child_frame_id`` = base_link; pose covariance = ``PoseEstimate.covariance``
  (6x6, world frame) when the engine gives one, else rows/cols 0-1 carry the planar
  position covariance of ``pose_marginal`` if known, and components the stack does not
  estimate get ``UNKNOWN_VARIANCE`` (``geometry.pose_covariance``).
- **TF** -> ``tf2_msgs/TFMessage`` (REP-105 map -> odom -> base_link): one
  ``TransformStamped`` per edge, parent in ``header.frame_id``, stamped with the pose.
- **Target estimate** ``[X, Ẋ, Y, Ẏ]`` with 4x4 covariance -> ``nav_msgs/Odometry``:
  ``child_frame_id`` = target id, a frame with world-aligned axes, so that
  ``pose.position`` = (X, Y, 0), ``twist.linear`` = (Ẋ, Ẏ, 0), pose covariance[0:2, 0:2]
  = cov(X, Y), twist covariance[0:2, 0:2] = cov(Ẋ, Ẏ). The position-velocity cross terms
  do not fit in Odometry; the full 4x4 is in the run log (``TargetEstimate``).
- **Detection** (input) <- ``nav_msgs/Odometry``: the mapping shared with ROS 1,
  ``bridge.detections`` (frame, target id, position, R, stamp on the robot's clock).
  In a ``field run`` (frame ``<robot>/base_link_enu``) they become the device
  ``ros2_detections`` (field/bridge_inputs.py): its raw log form is the detection
  re-encoded as the stack's version-1 JSON (drivers/detections.py), not the DDS CDR
  bytes, so ``field replay`` re-decodes it.
- **Velocity command** (input) <- ``geometry_msgs/Twist``: ``linear.x`` (m/s) and
  ``angular.z`` (rad/s); a skid-steer base uses nothing else.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import TransformStamped, Twist
from nav_msgs.msg import Odometry
from visualization_msgs.msg import Marker, MarkerArray

from bridge import detections
from bridge.detections import MessageError
from bridge.ros2.geometry import ellipse_axes, pose_covariance
from estimation.types import FloatArray, PoseEstimate, TargetDetection

try:
    from tf2_msgs.msg import TFMessage
except ImportError as _err:  # generated, not a wheel: bridge/ros2/interfaces/tf2_msgs
    raise ImportError(
        "tf2_msgs is not importable: it has no PyPI wheel and is built into the venv by "
        "`bash scripts/build-ros2-interfaces.sh` (make's install step runs it)"
    ) from _err

#: Variance for components a message must carry but the stack does not estimate.
UNKNOWN_VARIANCE = 1e6


def to_time(stamp: float) -> Time:
    sec = math.floor(stamp)
    nanosec = round((stamp - sec) * 1e9)
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return Time(sec=int(sec), nanosec=int(nanosec))


def from_time(time: Time) -> float:
    return float(time.sec) + 1e-9 * float(time.nanosec)


def _covariance6(planar: FloatArray | None) -> np.ndarray:
    cov = np.diag([UNKNOWN_VARIANCE] * 6)
    if planar is not None:
        cov[:2, :2] = np.asarray(planar, dtype=np.float64)
    return cov.reshape(36)


def slam_odometry(
    pose: PoseEstimate, planar_covariance: FloatArray | None, map_frame: str, base_frame: str
) -> Odometry:
    """The SLAM pose as Odometry (module docstring); ``ValueError`` for a bad covariance."""
    msg = Odometry()
    msg.header.stamp = to_time(pose.stamp)
    msg.header.frame_id = map_frame
    msg.child_frame_id = base_frame
    p = msg.pose.pose
    p.position.x, p.position.y, p.position.z = (float(v) for v in pose.position)
    q = pose.orientation_xyzw
    p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = (float(v) for v in q)
    msg.pose.covariance = pose_covariance(pose, planar_covariance, UNKNOWN_VARIANCE).reshape(36)
    msg.twist.covariance = _covariance6(None)
    return msg


def target_odometry(
    stamp: float, target_id: str, state: FloatArray, covariance: FloatArray, map_frame: str
) -> Odometry:
    """A target estimate ``[X, Ẋ, Y, Ẏ]`` (4x4 covariance) as Odometry (module docstring)."""
    x = np.asarray(state, dtype=np.float64)
    P = np.asarray(covariance, dtype=np.float64)
    if x.shape != (4,) or P.shape != (4, 4):
        raise ValueError(f"target state/covariance must be (4,)/(4, 4), got {x.shape}/{P.shape}")
    msg = Odometry()
    msg.header.stamp = to_time(stamp)
    msg.header.frame_id = map_frame
    msg.child_frame_id = target_id
    msg.pose.pose.position.x, msg.pose.pose.position.y = float(x[0]), float(x[2])
    msg.pose.pose.orientation.w = 1.0
    msg.twist.twist.linear.x, msg.twist.twist.linear.y = float(x[1]), float(x[3])
    msg.pose.covariance = _covariance6(P[np.ix_([0, 2], [0, 2])])
    msg.twist.covariance = _covariance6(P[np.ix_([1, 3], [1, 3])])
    return msg


def target_from_odometry(msg: Odometry) -> tuple[str, FloatArray, FloatArray]:
    """Inverse of ``target_odometry``: (id, state, 4x4 covariance without cross terms)."""
    pose_cov = np.asarray(msg.pose.covariance, dtype=np.float64).reshape(6, 6)[:2, :2]
    twist_cov = np.asarray(msg.twist.covariance, dtype=np.float64).reshape(6, 6)[:2, :2]
    state = np.array(
        [msg.pose.pose.position.x, msg.twist.twist.linear.x,
         msg.pose.pose.position.y, msg.twist.twist.linear.y]
    )  # fmt: skip
    cov = np.zeros((4, 4))
    cov[np.ix_([0, 2], [0, 2])] = pose_cov
    cov[np.ix_([1, 3], [1, 3])] = twist_cov
    return msg.child_frame_id, state, cov


def detection_from_odometry(msg: Odometry, expected_frame: str) -> TargetDetection:
    """A ``TargetDetection`` from a detection message (``bridge.detections``);
    ``MessageError`` says why not."""
    return detections.detection_from_odometry(msg, from_time(msg.header.stamp), expected_frame)


def command_from_twist(msg: Twist) -> tuple[float, float]:
    """(linear.x m/s, angular.z rad/s); ``MessageError`` for non-finite values."""
    v, omega = float(msg.linear.x), float(msg.angular.z)
    if not (math.isfinite(v) and math.isfinite(omega)):
        raise MessageError("cmd_vel has non-finite linear.x or angular.z")
    return v, omega


def transform(
    stamp: float, parent: str, child: str, position: FloatArray, xyzw: FloatArray
) -> TransformStamped:
    msg = TransformStamped()
    msg.header.stamp = to_time(stamp)
    msg.header.frame_id = parent
    msg.child_frame_id = child
    t = msg.transform.translation
    t.x, t.y, t.z = (float(v) for v in position)
    r = msg.transform.rotation
    r.x, r.y, r.z, r.w = (float(v) for v in xyzw)
    return msg


def tf_message(transforms: Sequence[TransformStamped]) -> TFMessage:
    return TFMessage(transforms=list(transforms))


def ellipse_marker(
    stamp: float, frame: str, namespace: str, marker_id: int,
    center: Sequence[float], covariance: FloatArray, rgba: Sequence[float],
) -> Marker:  # fmt: skip
    """A flat cylinder covering the 95 % region of a 2-D Gaussian (axes = eigenvectors)."""
    major, minor, yaw = ellipse_axes(covariance)
    m = Marker()
    m.header.stamp = to_time(stamp)
    m.header.frame_id = frame
    m.ns, m.id, m.type, m.action = namespace, int(marker_id), Marker.CYLINDER, Marker.ADD
    m.pose.position.x, m.pose.position.y = float(center[0]), float(center[1])
    m.pose.orientation.z, m.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    m.scale.x, m.scale.y = major, minor
    m.scale.z = 0.05
    m.color.r, m.color.g, m.color.b, m.color.a = (float(c) for c in rgba)
    return m


def ellipse_array(markers: Sequence[Marker]) -> MarkerArray:
    return MarkerArray(markers=list(markers))


def diagnostics(
    stamp: float, statuses: Mapping[str, tuple[int, str, Mapping[str, object]]], hardware_id: str
) -> DiagnosticArray:
    """``DiagnosticArray`` with one status per component: name -> (level, message, values).

    Levels are ``DiagnosticStatus`` OK=0, WARN=1, ERROR=2, STALE=3.
    """
    msg = DiagnosticArray()
    msg.header.stamp = to_time(stamp)
    for name, (level, text, values) in statuses.items():
        status = DiagnosticStatus(
            level=bytes([int(level)]), name=name, message=text, hardware_id=hardware_id
        )
        status.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
        msg.status.append(status)
    return msg
