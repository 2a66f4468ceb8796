"""An independent ROS 2 process for ``test_bridges.py``: plain rclpy, no ``bridge`` import.

Subscribes to a robot's outputs, streams ``cmd_vel`` (0.5 m/s straight) for 4 s once the
first SLAM pose arrived, and prints a JSON summary of what it received.
Usage: bridges_probe_proc.py NAMESPACE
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

ns = sys.argv[1].rstrip("/")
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
got["pose_count"] = len(got["poses"])
got["first_pose"] = got["poses"][0] if got["poses"] else None
del got["poses"]
got.setdefault("stamps", [])
node.destroy_node()
rclpy.shutdown()
print(json.dumps(got))
