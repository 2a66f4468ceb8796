"""An independent ROS 2 process for ``test_bridges.py``: plain rclpy, no ``bridge`` import.

Subscribes to a robot's outputs, streams ``cmd_vel`` (0.5 m/s straight) for 4 s once the
first SLAM pose arrived, then, with the robot stopped, publishes detections of target
``t9`` (not in the scenario) at world ``TARGET`` on ``<ns>/detections`` as nav_msgs/Odometry
per bridge/ros2/messages.py (pose = target minus robot in ``<robot>/base_link_enu``, R in
covariance[0:2, 0:2], stamped on the robot's clock: its last SLAM pose stamp + ``AHEAD_S``),
plus one in a wrong frame, and prints a JSON summary of what it received.
Usage: bridges_probe_proc.py NAMESPACE ROBOT
"""

from __future__ import annotations

import json
import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from visualization_msgs.msg import MarkerArray

DRIVE_S = 4.0
DETECT_S, DETECT_HZ, AHEAD_S = 5.0, 4.0, 1.0
TARGET, R_VAR = (8.0, 3.0), 0.04

ns, robot = sys.argv[1].rstrip("/"), sys.argv[2]
rclpy.init()
node = rclpy.create_node("bridges_probe")
got: dict = {"poses": [], "targets": {}, "markers": None, "diagnostics": {}}


def on_pose(m: Odometry) -> None:
    got.setdefault("stamps", []).append(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec)
    got["poses"].append({
        "frame": m.header.frame_id, "child": m.child_frame_id,
        "stamp": m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec,
        "xy": [m.pose.pose.position.x, m.pose.pose.position.y],
        "cov": list(map(float, m.pose.covariance)),
    })  # fmt: skip


def on_target(m: Odometry) -> None:
    if m.child_frame_id == "t9":
        cov = m.pose.covariance
        got.setdefault("t9_track", []).append(
            [m.pose.pose.position.x, m.pose.pose.position.y, cov[0] + cov[7]]
        )
    got["targets"][m.child_frame_id] = {
        "frame": m.header.frame_id, "pos": [m.pose.pose.position.x, m.pose.pose.position.y],
        "pose_cov": list(map(float, m.pose.covariance)),
        "twist_cov": list(map(float, m.twist.covariance)),
    }  # fmt: skip


def on_markers(m: MarkerArray) -> None:
    got["markers"] = [{"id": k.id, "scale": [k.scale.x, k.scale.y]} for k in m.markers]


def on_diag(m: DiagnosticArray) -> None:
    for s in m.status:
        level = s.level[0] if isinstance(s.level, bytes) else s.level
        values = {kv.key: kv.value for kv in s.values}
        got["diagnostics"][s.name] = {"level": level, "message": s.message, "values": values}


node.create_subscription(Odometry, f"{ns}/slam/odometry", on_pose, 10)
node.create_subscription(Odometry, f"{ns}/targets/estimates", on_target, 20)
node.create_subscription(MarkerArray, f"{ns}/targets/markers", on_markers, 10)
node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
cmd = node.create_publisher(Twist, f"{ns}/cmd_vel", 10)
deadline = time.monotonic() + 45
while time.monotonic() < deadline and not got["poses"]:
    rclpy.spin_once(node, timeout_sec=0.05)
got["pose_before_drive"] = got["poses"][-1] if got["poses"] else None
forward = Twist()
forward.linear.x = 0.5
drive_end = time.monotonic() + DRIVE_S
next_cmd = time.monotonic()
while time.monotonic() < min(drive_end, deadline):
    if time.monotonic() >= next_cmd:
        cmd.publish(forward)
        next_cmd += 0.1
    rclpy.spin_once(node, timeout_sec=0.02)
cmd.publish(Twist())  # stop
settle = time.monotonic() + 1.5
while time.monotonic() < min(settle, deadline):
    rclpy.spin_once(node, timeout_sec=0.05)
got["pose_after_drive"] = got["poses"][-1] if got["poses"] else None
det = node.create_publisher(Odometry, f"{ns}/detections", 10)


def detection(frame: str) -> Odometry:
    """t9 seen from the robot's last SLAM pose (it stands still now)."""
    m = Odometry()
    stamp = got["poses"][-1]["stamp"] + AHEAD_S
    m.header.stamp.sec, m.header.stamp.nanosec = int(stamp), int((stamp % 1.0) * 1e9)
    m.header.frame_id, m.child_frame_id = frame, "t9"
    x, y = got["poses"][-1]["xy"]
    m.pose.pose.position.x, m.pose.pose.position.y = TARGET[0] - x, TARGET[1] - y
    cov = [0.0] * 36
    cov[0] = cov[7] = R_VAR
    m.pose.covariance = cov
    return m


got["t9_before"] = len(got.get("t9_track", []))
got["detections_sent"] = 0
if got["poses"]:
    det.publish(detection("map"))  # wrong frame: the bridge rejects it
    detect_end = time.monotonic() + DETECT_S
    next_det = time.monotonic()
    while time.monotonic() < min(detect_end, deadline + DETECT_S):
        if time.monotonic() >= next_det:
            det.publish(detection(f"{robot}/base_link_enu"))
            got["detections_sent"] += 1
            next_det += 1.0 / DETECT_HZ
        rclpy.spin_once(node, timeout_sec=0.02)
    settle = time.monotonic() + 2.0
    while time.monotonic() < settle:
        rclpy.spin_once(node, timeout_sec=0.05)
got["target_world"] = TARGET
got["pose_count"] = len(got["poses"])
got["first_pose"] = got["poses"][0] if got["poses"] else None
del got["poses"]
got.setdefault("stamps", [])
node.destroy_node()
rclpy.shutdown()
print(json.dumps(got))
