"""The stack side of the ROS 2 test: a ``Ros2Bridge`` publishing canned outputs at 10 Hz.

Frames are prefixed with the namespace as ``field.bridges`` does. The SLAM pose moves
with its stamp (``pose_at`` below, mirrored in test_ros2_bridge.py) and carries a full
6x6 covariance. Runs until its stdin closes, then prints a JSON summary of the inputs it
handed on and of the calls it refused. Usage: ros2_bridge_proc.py NAMESPACE
"""

from __future__ import annotations

import json
import queue
import sys
import threading
import time

import numpy as np

from bridge.ros2.publisher import Ros2Bridge, Ros2Frames
from estimation.types import PoseEstimate

ns = sys.argv[1]
commands: queue.SimpleQueue = queue.SimpleQueue()
detections: queue.SimpleQueue = queue.SimpleQueue()
frames = Ros2Frames(odom=f"{ns}/odom", base=f"{ns}/base_link", detection=f"{ns}/base_link_enu")
bridge = Ros2Bridge(
    ns, on_cmd_vel=lambda v, w: commands.put((v, w)), on_detection=detections.put, frames=frames
)
stop = threading.Event()
threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
planar_cov = np.array([[0.5, 0.1], [0.1, 0.8]])  # ignored: the pose has its own covariance
pose_cov = np.diag([0.5, 0.8, 0.05, 0.01, 0.02, 0.03]) + 0.001 * np.arange(36).reshape(6, 6)
pose_cov = (pose_cov + pose_cov.T) / 2
target_cov = np.diag([1.0, 0.1, 2.0, 0.2])
target_cov[0, 2] = target_cov[2, 0] = 0.3


def pose_at(stamp: float) -> PoseEstimate:
    s = stamp - 1000.0
    yaw = 0.4 + 0.1 * s
    quat = np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])
    return PoseEstimate(stamp, np.array([1.0 + 0.5 * s, 2.0 - 0.2 * s, 0.3]), quat, pose_cov)


refused = []
first = pose_at(999.0)
bad_cov = PoseEstimate(999.0, first.position, first.orientation_xyzw, np.eye(5))
# refused before anything is published: odom_pose with a static map -> odom, a 5x5 covariance
for bad in ({"pose": first, "odom_pose": first}, {"pose": bad_cov}):
    try:
        bridge.publish_pose(**bad)
    except ValueError as err:
        refused.append(str(err))
step = 0
while not stop.is_set():
    stamp = 1000.0 + 0.1 * step
    bridge.publish_pose(pose_at(stamp), planar_cov)
    bridge.publish_targets(
        stamp,
        {"t1": (np.array([5.0, 0.5, 6.0, -0.5]), target_cov),
         "t2": (np.array([-3.0, 0.0, 1.0, 0.0]), np.eye(4))},
    )  # fmt: skip
    bridge.publish_health(stamp, {"slam": {"level": 0, "message": "ok", "keyframes": 12}})
    step += 1
    time.sleep(0.1)
got_commands, got_detections = [], []
while not commands.empty():
    got_commands.append(commands.get())
while not detections.empty():
    d = detections.get()
    got_detections.append(
        {"stamp": d.stamp, "target": d.target_id, "z": d.relative_position.tolist(),
         "R": d.covariance.tolist()}
    )  # fmt: skip
summary = {
    "commands": got_commands,
    "detections": got_detections,
    "rejected": dict(bridge.rejected),
    "refused_calls": refused,
    "pose_cov": pose_cov.tolist(),
}
bridge.close()
print(json.dumps(summary))
