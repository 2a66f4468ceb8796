"""The stack side of the ROS 2 test: a ``Ros2Bridge`` publishing canned outputs at 10 Hz.

Runs until its stdin closes, then prints a JSON summary of the inputs it handed on.
Usage: ros2_bridge_proc.py NAMESPACE
"""

from __future__ import annotations

import json
import queue
import sys
import threading
import time

import numpy as np

from bridge.ros2.publisher import TF_AVAILABLE, Ros2Bridge
from estimation.types import PoseEstimate

ns = sys.argv[1]
commands: queue.SimpleQueue = queue.SimpleQueue()
detections: queue.SimpleQueue = queue.SimpleQueue()
bridge = Ros2Bridge(ns, on_cmd_vel=lambda v, w: commands.put((v, w)), on_detection=detections.put)
stop = threading.Event()
threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
yaw = 0.4
pose_cov = np.array([[0.5, 0.1], [0.1, 0.8]])
target_cov = np.diag([1.0, 0.1, 2.0, 0.2])
target_cov[0, 2] = target_cov[2, 0] = 0.3
stamp = 1000.0
while not stop.is_set():
    quat = np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])
    bridge.publish_pose(PoseEstimate(stamp, np.array([1.0, 2.0, 0.0]), quat), pose_cov)
    bridge.publish_targets(
        stamp,
        {"t1": (np.array([5.0, 0.5, 6.0, -0.5]), target_cov),
         "t2": (np.array([-3.0, 0.0, 1.0, 0.0]), np.eye(4))},
    )  # fmt: skip
    bridge.publish_health(stamp, {"slam": {"level": 0, "message": "ok", "keyframes": 12}})
    stamp += 0.1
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
    "tf_available": TF_AVAILABLE,
}
bridge.close()
print(json.dumps(summary))
