"""Detections from ROS 1: ``/<ns>/detections`` (nav_msgs/Odometry) -> ``on_detection``.

The mapping is the one the ROS 2 bridge uses, ``bridge.detections`` (frame
``frame`` with world-aligned axes centred on the robot, child frame = target id,
position = target minus robot, R in ``pose.covariance[0:2, 0:2]``, ``header.stamp`` on
the robot's clock, converted as roscpp does, ``ros1_wire.ros1_seconds``). Invalid
messages are counted per reason in ``rejected`` and never reach ``on_detection``.
rospy runs the callback on the topic's own thread: ``on_detection`` must not block.
Import after ``bridge.ros1.ros1_path.enable_ros1()``; needs ``rospy.init_node`` done.
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable

import rospy
from nav_msgs.msg import Odometry

from bridge.detections import MessageError, detection_from_odometry
from bridge.ros1.ros1_wire import ros1_seconds
from estimation.types import TargetDetection


class Ros1DetectionInput:
    """A rospy subscriber of ``/<namespace>/detections``, until ``close``."""

    def __init__(
        self,
        namespace: str,
        frame: str,
        on_detection: Callable[[TargetDetection], None],
        queue_size: int = 100,
    ) -> None:
        self.topic = f"/{namespace.strip('/')}/detections"
        self.frame = frame
        self._on_detection = on_detection
        self._lock = threading.Lock()
        self.accepted = 0
        self.rejected: Counter[str] = Counter()
        self._sub = rospy.Subscriber(self.topic, Odometry, self._message, queue_size=queue_size)

    def _message(self, msg: Odometry) -> None:
        stamp = ros1_seconds(msg.header.stamp.secs, msg.header.stamp.nsecs)
        try:
            detection = detection_from_odometry(msg, stamp, self.frame)
        except MessageError as err:
            with self._lock:
                self.rejected[f"detections: {err}"] += 1
            return
        with self._lock:
            self.accepted += 1
        self._on_detection(detection)

    def counts(self) -> dict[str, object]:
        """``accepted detections`` and ``rejected detections: <reason>`` (for diagnostics)."""
        with self._lock:
            rejected = {f"rejected {k}": v for k, v in self.rejected.items()}
            return {"accepted detections": self.accepted, **rejected}

    def close(self) -> None:
        self._sub.unregister()
