"""An independent ROS 2 process: subscribes to a robot's outputs and sends it inputs.

Plain rclpy (no ``bridge`` import). Prints a JSON summary of what it received.
Usage: ros2_probe_proc.py NAMESPACE
"""

from __future__ import annotations

import json
import math
import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from visualization_msgs.msg import MarkerArray

ns = sys.argv[1]
rclpy.init()
node = rclpy.create_node("probe")
got: dict = {"pose": None, "targets": {}, "markers": None, "diagnostics": None}


def on_pose(m: Odometry) -> None:
    got["pose"] = {"frame": m.header.frame_id, "child": m.child_frame_id,
                   "stamp": m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec,
                   "xy": [m.pose.pose.position.x, m.pose.pose.position.y],
                   "cov": list(map(float, m.pose.covariance))}  # fmt: skip


def on_target(m: Odometry) -> None:
    got["targets"][m.child_frame_id] = {
        "frame": m.header.frame_id, "pos": [m.pose.pose.position.x, m.pose.pose.position.y],
        "vel": [m.twist.twist.linear.x, m.twist.twist.linear.y],
        "pose_cov": list(map(float, m.pose.covariance)),
        "twist_cov": list(map(float, m.twist.covariance)),
    }  # fmt: skip


def on_markers(m: MarkerArray) -> None:
    got["markers"] = [{"ns": k.ns, "id": k.id, "type": k.type, "scale": [k.scale.x, k.scale.y],
                       "yaw": 2 * math.atan2(k.pose.orientation.z, k.pose.orientation.w)}
                      for k in m.markers]  # fmt: skip


def on_diag(m: DiagnosticArray) -> None:
    got["diagnostics"] = {s.name: {"level": s.level[0] if isinstance(s.level, bytes) else s.level,
                                   "message": s.message,
                                   "values": {kv.key: kv.value for kv in s.values}}
                          for s in m.status}  # fmt: skip


node.create_subscription(Odometry, f"/{ns}/slam/odometry", on_pose, 10)
node.create_subscription(Odometry, f"/{ns}/targets/estimates", on_target, 10)
node.create_subscription(MarkerArray, f"/{ns}/targets/markers", on_markers, 10)
node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
cmd = node.create_publisher(Twist, f"/{ns}/cmd_vel", 10)
det = node.create_publisher(Odometry, f"/{ns}/detections", 10)


def detection(frame: str, child: str, cov_xy: tuple[float, float, float]) -> Odometry:
    m = Odometry()
    m.header.frame_id, m.child_frame_id = frame, child
    m.header.stamp.sec, m.header.stamp.nanosec = 1000, 500_000_000
    m.pose.pose.position.x, m.pose.pose.position.y = 3.0, 4.0
    c = [0.0] * 36
    c[0], c[1], c[6], c[7] = cov_xy[0], cov_xy[2], cov_xy[2], cov_xy[1]
    m.pose.covariance = c
    return m


deadline = time.monotonic() + 30
while time.monotonic() < deadline and (
    cmd.get_subscription_count() == 0 or det.get_subscription_count() == 0
):
    rclpy.spin_once(node, timeout_sec=0.05)
sent = cmd.get_subscription_count() > 0 and det.get_subscription_count() > 0
if sent:
    good, bad = Twist(), Twist()
    good.linear.x, good.angular.z = 0.5, 0.1
    bad.linear.x = float("nan")
    cmd.publish(good)
    cmd.publish(bad)
    det.publish(detection("base_link_enu", "t1", (0.2, 0.3, 0.05)))
    det.publish(detection("map", "t1", (0.2, 0.3, 0.05)))  # wrong frame
    det.publish(detection("base_link_enu", "", (0.2, 0.3, 0.05)))  # no target id
    det.publish(detection("base_link_enu", "t2", (0.2, 0.3, 0.9)))  # not positive definite
while time.monotonic() < deadline and not (
    got["pose"] and len(got["targets"]) == 2 and got["markers"] and got["diagnostics"]
):
    rclpy.spin_once(node, timeout_sec=0.05)
time.sleep(0.5)  # let the inputs arrive before the bridge is stopped
got["inputs_sent"] = sent
node.destroy_node()
rclpy.shutdown()
print(json.dumps(got))
