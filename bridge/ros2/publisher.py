"""A per-robot ROS 2 node: publishes the stack's outputs, hands two inputs to callbacks.

Topics (relative to the robot namespace, e.g. ``/husky1/...``; mappings in
``bridge.ros2.messages``):

| dir | topic | type |
|---|---|---|
| out | ``slam/odometry`` | nav_msgs/Odometry (map -> base_link, pose covariance) |
| out | ``targets/estimates`` | nav_msgs/Odometry, one message per target |
| out | ``targets/markers`` | visualization_msgs/MarkerArray, 95 % covariance ellipses |
| out | ``/tf_static`` | tf2_msgs/TFMessage map -> odom, the identity, once (latched) |
| out | ``/tf`` | tf2_msgs/TFMessage odom -> base_link = the SLAM pose, at every pose |
| out | ``/diagnostics`` | diagnostic_msgs/DiagnosticArray |
| in | ``cmd_vel`` | geometry_msgs/Twist -> ``on_cmd_vel(v, omega)`` |
| in | ``detections`` | nav_msgs/Odometry -> ``on_detection(TargetDetection)``: target pose
  in ``frames.detection`` (robot-centred, world-aligned axes), child frame = target id
  (``messages.detection_from_odometry``) |

TF follows REP-105 with the frame names of ``Ros2Frames`` (``field.bridges`` prefixes
odom and base_link with the robot id, so that robots share ``map`` and the global
``/tf``). The stack's engines estimate one pose, in map, and no separate continuous
odometry, so map -> odom is the identity (as LIO-SAM publishes it) and goes on
``/tf_static`` (transient local: late subscribers get it), and odom -> base_link carries
the SLAM pose, stamped with it. A caller that has a continuous odometry estimate creates
the bridge with ``static_map_odom=False`` and passes ``odom_pose``: then both edges go on
``/tf`` (map -> odom = the SLAM correction, ``geometry.rep105_transforms``).
``tf2_msgs`` has no PyPI wheel: it is generated into the venv by
``scripts/build-ros2-interfaces.sh`` (``bridge.ros2.messages`` says so when it is missing).

The node spins in its own thread and its own rclpy ``Context``. Callbacks run on that
thread and must not block: pass e.g. ``queue.put_nowait``. Invalid input messages are
counted per reason in ``rejected`` and never reach the callbacks.
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from visualization_msgs.msg import MarkerArray

from bridge.ros2 import messages
from bridge.ros2.geometry import rep105_transforms
from bridge.ros2.messages import TFMessage
from estimation.types import FloatArray, PoseEstimate, TargetDetection

TARGET_RGBA = (1.0, 0.4, 0.0, 0.6)
#: tf2's broadcaster profiles: /tf keeps the last 100, /tf_static the last one, latched
TF_QOS = QoSProfile(depth=100)
TF_STATIC_QOS = QoSProfile(
    depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE
)


@dataclass(frozen=True)
class Ros2Frames:
    """REP-105 frame names (prefixed per robot by the caller when several share /tf)."""

    map: str = "map"
    odom: str = "odom"
    base: str = "base_link"
    #: Robot-centred frame with world-aligned axes in which detections are expressed.
    detection: str = "base_link_enu"


class Ros2Bridge:
    """One robot's ROS 2 node (see the module docstring for topics)."""

    def __init__(
        self,
        namespace: str,
        on_cmd_vel: Callable[[float, float], None] | None = None,
        on_detection: Callable[[TargetDetection], None] | None = None,
        frames: Ros2Frames | None = None,
        node_name: str = "fieldstack_bridge",
        domain_id: int | None = None,
        static_map_odom: bool = True,
    ) -> None:
        self.frames = frames or Ros2Frames()
        self.static_map_odom = static_map_odom
        self._static_sent = False
        self.namespace = namespace
        self._on_cmd_vel = on_cmd_vel
        self._on_detection = on_detection
        self.rejected: Counter[str] = Counter()
        self.accepted: Counter[str] = Counter()
        self._context = rclpy.Context()
        rclpy.init(context=self._context, domain_id=domain_id)
        self.node = rclpy.create_node(node_name, namespace=namespace, context=self._context)
        self._pub_pose = self.node.create_publisher(Odometry, "slam/odometry", 10)
        self._pub_targets = self.node.create_publisher(Odometry, "targets/estimates", 10)
        self._pub_markers = self.node.create_publisher(MarkerArray, "targets/markers", 10)
        self._pub_tf = self.node.create_publisher(TFMessage, "/tf", TF_QOS)
        self._pub_tf_static = self.node.create_publisher(TFMessage, "/tf_static", TF_STATIC_QOS)
        self._pub_diag = self.node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.node.create_subscription(Twist, "cmd_vel", self._cmd_vel, 10)
        self.node.create_subscription(Odometry, "detections", self._detection, 10)
        self._marker_ids: dict[str, int] = {}
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name=f"ros2-{namespace}", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self._executor.spin_once(timeout_sec=0.05)

    # -- inputs --------------------------------------------------------------------------
    def _cmd_vel(self, msg: Twist) -> None:
        try:
            v, omega = messages.command_from_twist(msg)
        except messages.MessageError:
            self.rejected["cmd_vel: non-finite"] += 1
            return
        self.accepted["cmd_vel"] += 1
        if self._on_cmd_vel is not None:
            self._on_cmd_vel(v, omega)

    def _detection(self, msg: Odometry) -> None:
        try:
            detection = messages.detection_from_odometry(msg, self.frames.detection)
        except messages.MessageError as err:
            self.rejected[f"detections: {err}"] += 1
            return
        self.accepted["detections"] += 1
        if self._on_detection is not None:
            self._on_detection(detection)

    # -- outputs -------------------------------------------------------------------------
    def publish_pose(
        self,
        pose: PoseEstimate,
        planar_covariance: FloatArray | None = None,
        odom_pose: PoseEstimate | None = None,
    ) -> None:
        """SLAM pose in map, and TF map -> odom -> base_link (REP-105, module docstring).

        The Odometry covariance is ``pose.covariance`` when given, else ``planar_covariance``
        in the position block (``messages.slam_odometry``). ``odom_pose`` is the continuous
        odometry estimate of base_link in odom, only for ``static_map_odom=False``;
        ``ValueError`` otherwise, or for a malformed covariance (nothing is published then).
        """
        if self.static_map_odom and odom_pose is not None:
            raise ValueError("odom_pose given, but this bridge publishes map -> odom static")
        f = self.frames
        odometry = messages.slam_odometry(pose, planar_covariance, f.map, f.base)
        map_odom, odom_base = rep105_transforms(pose, odom_pose)
        edges = [messages.transform(pose.stamp, f.odom, f.base, *odom_base)]
        if not self.static_map_odom:
            edges.insert(0, messages.transform(pose.stamp, f.map, f.odom, *map_odom))
        elif not self._static_sent:
            static = messages.transform(pose.stamp, f.map, f.odom, *map_odom)
            self._pub_tf_static.publish(messages.tf_message([static]))
            self._static_sent = True
        self._pub_pose.publish(odometry)
        self._pub_tf.publish(messages.tf_message(edges))

    def publish_targets(
        self, stamp: float, estimates: Mapping[str, tuple[FloatArray, FloatArray]]
    ) -> None:
        """Target estimates (id -> (state [X, Ẋ, Y, Ẏ], 4x4 covariance)) and their ellipses."""
        markers = []
        for target_id, (state, cov) in estimates.items():
            self._pub_targets.publish(
                messages.target_odometry(stamp, target_id, state, cov, self.frames.map)
            )
            marker_id = self._marker_ids.setdefault(target_id, len(self._marker_ids))
            position_cov = np.asarray(cov)[np.ix_([0, 2], [0, 2])]
            center = (state[0], state[2])
            marker = messages.ellipse_marker(
                stamp, self.frames.map, "targets", marker_id, center, position_cov, TARGET_RGBA
            )
            markers.append(marker)
        self._pub_markers.publish(messages.ellipse_array(markers))

    def publish_health(self, stamp: float, components: Mapping[str, Mapping[str, object]]) -> None:
        """Diagnostics: one status per component; a component's ``level`` key (0-3) sets its
        level, ``message`` its text. The bridge's own counters are added as ``ros2_bridge``."""
        statuses: dict[str, tuple[int, str, Mapping[str, object]]] = {}
        for name, values in components.items():
            rest = {k: v for k, v in values.items() if k not in ("level", "message")}
            level = int(values.get("level", 0))  # type: ignore[call-overload]
            statuses[f"{self.namespace}/{name}"] = (level, str(values.get("message", "")), rest)
        own: dict[str, object] = {f"accepted {k}": v for k, v in self.accepted.items()}
        own.update({f"rejected {k}": v for k, v in self.rejected.items()})
        map_odom = "/tf_static identity" if self.static_map_odom else "/tf from odom_pose"
        own["tf"] = (
            f"{self.frames.map} -> {self.frames.odom}: {map_odom}; "
            f"{self.frames.odom} -> {self.frames.base}: /tf SLAM pose"
        )
        statuses[f"{self.namespace}/ros2_bridge"] = (0, "ok", own)
        self._pub_diag.publish(messages.diagnostics(stamp, statuses, self.namespace))

    def close(self) -> None:
        """Stop spinning, destroy the node and shut its context down."""
        self._stop.set()
        self._thread.join(timeout=5)
        self._executor.shutdown()
        self.node.destroy_node()
        self._context.try_shutdown()
