"""Publishes canned stack outputs with ``Ros1Outputs`` at 10 Hz until stdin closes.

Usage: ros1_outputs_proc.py NAMESPACE (ROS_MASTER_URI/ROS_IP set by the caller).
"""

from __future__ import annotations

import math
import sys
import threading
import time

import numpy as np

from bridge.ros1.ros1_path import enable_ros1

enable_ros1()

import rospy  # noqa: E402

from bridge.ros1.outputs import Ros1Outputs  # noqa: E402
from estimation.types import PoseEstimate  # noqa: E402


def quat(yaw: float) -> np.ndarray:
    return np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])


rospy.init_node("fieldstack_outputs", disable_signals=True)
out = Ros1Outputs(sys.argv[1])
stop = threading.Event()
threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
target_cov = np.diag([1.0, 0.1, 2.0, 0.2])
target_cov[0, 2] = target_cov[2, 0] = 0.3
stamp = 500.0
while not stop.is_set():
    slam = PoseEstimate(stamp, np.array([10.0, 5.0, 0.0]), quat(0.5))
    odom = PoseEstimate(stamp, np.array([9.0, 4.0, 0.0]), quat(0.3))  # drifted odometry
    out.publish_pose(slam, np.array([[0.4, 0.0], [0.0, 0.9]]), odom)
    out.publish_path([slam])
    out.publish_targets(stamp, {"t1": (np.array([5.0, 0.5, 6.0, -0.5]), target_cov)})
    out.publish_health(stamp, {"slam": {"level": 1, "message": "degraded", "keyframes": 3}})
    stamp += 0.1
    time.sleep(0.1)
out.close()
rospy.signal_shutdown("done")
