"""An independent ROS 2 process: subscribes to a robot's outputs and sends it inputs.

Plain rclpy (no ``bridge`` import). Subscribes to ``/tf_static`` only after ``/tf``
arrived, so the latched map -> odom must reach a late subscriber. Prints a JSON summary
of what it received. Usage: ros2_probe_proc.py NAMESPACE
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
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

ns = sys.argv[1]
rclpy.init()
node = rclpy.create_node("probe")
got: dict = {"pose": None, "poses": {}, "targets": {}, "markers": None, "diagnostics": None,
             "tf": [], "tf_static": [], "tf_types": []}  # fmt: skip


def stamp_of(header: Header) -> float:
    return header.stamp.sec + 1e-9 * header.stamp.nanosec


def on_pose(m: Odometry) -> None:
    p, q = m.pose.pose.position, m.pose.pose.orientation
    got["pose"] = {"frame": m.header.frame_id, "child": m.child_frame_id,
                   "stamp": stamp_of(m.header), "xy": [p.x, p.y],
                   "cov": list(map(float, m.pose.covariance))}  # fmt: skip
    got["poses"][f"{stamp_of(m.header):.3f}"] = [p.x, p.y, p.z, q.x, q.y, q.z, q.w]


def tf_records(m: TFMessage) -> list[dict]:
    out = []
    for t in m.transforms:
        if ns not in t.header.frame_id + t.child_frame_id:  # other runs share /tf
            continue
        tr, r = t.transform.translation, t.transform.rotation
        out.append({"parent": t.header.frame_id, "child": t.child_frame_id,
                    "stamp": stamp_of(t.header), "t": [tr.x, tr.y, tr.z],
                    "q": [r.x, r.y, r.z, r.w]})  # fmt: skip
    return out


def on_tf(m: TFMessage) -> None:
    got["tf"] = (got["tf"] + tf_records(m))[-200:]


def on_tf_static(m: TFMessage) -> None:
    got["tf_static"] += tf_records(m)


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
node.create_subscription(TFMessage, "/tf", on_tf, 100)
latched = QoSProfile(
    depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE
)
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
    enu = f"{ns}/base_link_enu"
    det.publish(detection(enu, "t1", (0.2, 0.3, 0.05)))
    det.publish(detection("map", "t1", (0.2, 0.3, 0.05)))  # wrong frame
    det.publish(detection(enu, "", (0.2, 0.3, 0.05)))  # no target id
    det.publish(detection(enu, "t2", (0.2, 0.3, 0.9)))  # not positive definite
static_sub = None
while time.monotonic() < deadline and not (
    got["pose"] and len(got["targets"]) == 2 and got["markers"] and got["diagnostics"]
    and len(got["tf"]) >= 5 and got["tf_static"]
):  # fmt: skip
    if got["tf"] and static_sub is None:  # map -> odom was published before this
        static_sub = node.create_subscription(TFMessage, "/tf_static", on_tf_static, latched)
    rclpy.spin_once(node, timeout_sec=0.05)
got["tf_types"] = sorted(
    {(i.topic_type, str(i.topic_type_hash)) for i in node.get_publishers_info_by_topic("/tf")
     if i.node_namespace == f"/{ns}"}
)  # fmt: skip
time.sleep(0.5)  # let the inputs arrive before the bridge is stopped
got["inputs_sent"] = sent
node.destroy_node()
rclpy.shutdown()
print(json.dumps(got))
