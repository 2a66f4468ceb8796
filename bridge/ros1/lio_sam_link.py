"""The ROS 1 side of ``LioSamEngine``: LIO-SAM's topics (ros-zenoh-integration.md §2.1).

Publishes the engine's inputs (names relative to ``namespace``, LIO-SAM params.yaml keys):

- ``points_raw`` (``pointCloudTopic``): sensor_msgs/PointCloud2, velodyne XYZIRT;
- ``imu_correct`` (``imuTopic``): sensor_msgs/Imu with orientation (9-axis);
- ``odometry/gps`` (``gpsTopic``): nav_msgs/Odometry, ENU about the datum.

Subscribes to ``lio_sam/mapping/odometry`` and ``lio_sam/mapping/path`` as
``rospy.AnyMsg``: the callbacks (rospy's threads, one per topic) hand the message's
ROS 1 bytes unchanged to the attached sink, ``sink(channel, bytes)`` with the channels
of ``bridge.ros1.lio_sam_outputs``; they touch no engine state. In a robot run the sink
records and injects them (``field.bridge_inputs.InputForwarder``); without one they are
counted as ignored. Import after ``bridge.ros1.ros1_path.enable_ros1()``; needs
``rospy.init_node`` done in this process.
"""

from __future__ import annotations

import functools
import threading
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import rospy
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu, PointCloud2

from bridge.ros1 import messages
from bridge.ros1.lio_sam_outputs import ODOMETRY_CHANNEL, PATH_CHANNEL
from estimation.types import FloatArray, ImuSample

#: ``sink(channel, ros1_bytes)`` of LIO-SAM's outputs
OutputSink = Callable[[str, bytes], None]


@dataclass(frozen=True)
class LioSamTopics:
    """Topic names (relative to the adapter's namespace) as in LIO-SAM's params.yaml."""

    points: str = "points_raw"
    imu: str = "imu_correct"
    gps: str = "odometry/gps"
    odometry: str = "lio_sam/mapping/odometry"
    path: str = "lio_sam/mapping/path"


@dataclass(frozen=True)
class LioSamFrames:
    odometry: str = "odom"  # odometryFrame
    lidar: str = "velodyne"
    imu: str = "imu_link"
    gps: str = "gps"


def topic_name(namespace: str, topic: str) -> str:
    ns = namespace.strip("/")
    return f"/{ns}/{topic}" if ns else f"/{topic}"


class Ros1LioSamLink:
    """Publishers of LIO-SAM's inputs and raw subscribers of its outputs."""

    def __init__(
        self,
        namespace: str = "",
        topics: LioSamTopics | None = None,
        frames: LioSamFrames | None = None,
        queue_size: int = 50,
    ) -> None:
        self.topics = topics or LioSamTopics()
        self.frames = frames or LioSamFrames()
        self.namespace = namespace
        t, ns = self.topics, namespace
        self._pub_points = rospy.Publisher(
            topic_name(ns, t.points), PointCloud2, queue_size=queue_size
        )
        self._pub_imu = rospy.Publisher(topic_name(ns, t.imu), Imu, queue_size=queue_size * 4)
        self._pub_gps = rospy.Publisher(topic_name(ns, t.gps), Odometry, queue_size=queue_size)
        self._lock = threading.Lock()
        self._sink: OutputSink | None = None
        self.counts: Counter[str] = Counter()
        self._subs = [
            rospy.Subscriber(
                topic_name(ns, topic), rospy.AnyMsg, functools.partial(self._on_output, channel)
            )
            for topic, channel in ((t.odometry, ODOMETRY_CHANNEL), (t.path, PATH_CHANNEL))
        ]

    def attach(self, sink: OutputSink | None) -> None:
        """Hand LIO-SAM's output bytes to ``sink`` from now on (``None``: stop)."""
        with self._lock:
            self._sink = sink

    def _on_output(self, channel: str, msg: rospy.AnyMsg) -> None:
        data = bytes(msg._buff)  # AnyMsg keeps the serialized message in ``_buff``
        with self._lock:
            sink = self._sink
            self.counts[f"{channel} received"] += 1
            if sink is None:
                self.counts[f"{channel} ignored: no sink"] += 1
                return
        sink(channel, data)

    def connected(self) -> bool:
        """True when LIO-SAM subscribes to the cloud, IMU and GPS topics."""
        pubs = (self._pub_points, self._pub_imu, self._pub_gps)
        return all(p.get_num_connections() > 0 for p in pubs)

    def send_cloud(self, stamp: float, points: np.ndarray) -> None:
        self._pub_points.publish(messages.cloud_message(stamp, points, self.frames.lidar))

    def send_imu(self, sample: ImuSample) -> None:
        self._pub_imu.publish(messages.imu_message(sample, self.frames.imu))

    def send_gps(self, stamp: float, position: FloatArray, covariance: FloatArray) -> None:
        self._pub_gps.publish(
            messages.gps_odometry(
                stamp, position, covariance, self.frames.odometry, self.frames.gps
            )
        )

    def close(self) -> None:
        self.attach(None)
        for sub in self._subs:
            sub.unregister()
        for pub in (self._pub_points, self._pub_imu, self._pub_gps):
            pub.unregister()
