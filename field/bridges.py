"""The ROS bridges of one robot run (``bridge:`` of a launch config; bridge/ros2, bridge/ros1).

- ``bridge.ros2``: a ``bridge.ros2.publisher.Ros2Bridge`` node under ``bridge.ros2_namespace``
  (default ``/<robot>``) gets, at every fusion round close, the SLAM pose
  (``slam/odometry``), the target estimates with their covariance (``targets/estimates``)
  and 95 % ellipses (``targets/markers``), TF per REP-105 (``map`` → ``<robot>/odom``
  identity on ``/tf_static``, ``<robot>/odom`` → ``<robot>/base_link`` = the SLAM pose on
  ``/tf``, tf2_msgs built by scripts/build-ros2-interfaces.sh) and the run's health
  (``/diagnostics``). Its
  ``cmd_vel`` goes to the base driver (``command_velocity``) when the config has a base
  and no ``drive`` script; otherwise ``cmd_vel`` is counted and not used. Its
  ``detections`` topic is the run's device ``ros2_detections`` (``field.bridge_inputs``).
- ``bridge.ros1``: ``bridge.ros1.outputs.Ros1Outputs`` on the ROS 1 master at
  ``bridge.ros1_master_uri``, under ``bridge.ros1_namespace`` (default ``/<robot>``):
  the same outputs plus ``slam/path`` and ``/tf``; its ``detections`` topic
  (``bridge.ros1.inputs``, the same mapping as ROS 2's, ``bridge.detections``) is the
  device ``ros1_detections``. ROS 1 takes no ``cmd_vel``.
- ``slam.engine: lio_sam``: ``bridge.ros1.lio_sam.LioSamEngine`` against an external
  LIO-SAM on that master (``field.bridge_ros1``); LIO-SAM's outputs are the device
  ``lio_sam``, recorded raw and injected like the detections (``Bridges.attach_node``).

One process uses ROS 1 or ROS 2, never both (``bridge.ros1.ros1_path``): ``check_bridges``
refuses such a config with a ``ConfigError`` naming both keys. Frames are prefixed by the
robot id (``<robot>/odom``, ``<robot>/base_link``) so robots can share ``map`` and ``/tf``.

SLAM pose covariance: ``PoseEstimate.covariance`` when the engine's ``pose`` gives one
(read-only, estimation/slam/pose_covariance.py); else, for LIO-SAM, the planar block of
its read-only shadow-graph marginal (approximate, bridge/ros1/README.md); else
``UNKNOWN_VARIANCE`` (asking an in-process engine's ``pose_marginal`` would add pose
nodes and break ``field replay``). The ``pose_covariance`` diagnostic says which.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from estimation.slam.base import SlamEngine, SlamError
from estimation.types import FloatArray, PoseEstimate
from field.bridge_inputs import CommandForwarder, DetectionForwarder, Inject, InputForwarder
from field.bridge_ros1 import BridgeError as BridgeError
from field.bridge_ros1 import attach_lio_sam, ros1_node, ros1_shutdown
from field.bridge_ros1 import start_lio_sam as start_lio_sam
from field.config import ConfigError, RobotConfig, SlamEngineName
from field.devices import ROS1_DETECTIONS, ROS2_DETECTIONS
from field.outputs import EstimateSink

if TYPE_CHECKING:
    from field.estimator import RobotEstimator

#: rounds between two ``slam/path`` messages on ROS 1 (a trajectory can be long)
PATH_EVERY_ROUNDS = 10
POSE_COVARIANCE_NOTE = "slam/odometry pose covariance unknown: the engine's pose gives none"


def check_bridges(config: RobotConfig, source: str | Path = "<config>") -> None:
    """Refuse bridge settings that cannot work in one process (``ConfigError``)."""
    b = config.bridge
    uses_ros1 = b.ros1 or config.slam.engine is SlamEngineName.LIO_SAM
    if b.ros2 and b.ros1:
        raise ConfigError(
            source, "bridge.ros2",
            "bridge.ros2 and bridge.ros1 are both true, but one process cannot use ROS 1 and "
            "ROS 2 (their message packages share names)",
            "keep one of bridge.ros2 and bridge.ros1",
        )  # fmt: skip
    if b.ros2 and config.slam.engine is SlamEngineName.LIO_SAM:
        raise ConfigError(
            source, "bridge.ros2",
            "slam.engine lio_sam talks ROS 1 in this process, and bridge.ros2 would load "
            "ROS 2 into it too (their message packages share names)",
            "set bridge.ros2: false (bridge.ros1: true gives the same outputs in ROS 1), or "
            "choose another slam.engine",
        )  # fmt: skip
    if uses_ros1 and not b.ros1_master_uri:
        key = "bridge.ros1" if b.ros1 else "slam.engine"
        raise ConfigError(
            source, "bridge.ros1_master_uri",
            f"missing, but {key} needs a ROS 1 master",
            "set bridge.ros1_master_uri, e.g. http://127.0.0.1:11311",
        )  # fmt: skip


# ---------------------------------------------------------------------------- sinks
#: how far behind the round stamp a published pose may be (s): at a round close the
#: wheel odometry can lag the watermark (set by the fastest device) by a few periods
POSE_LAGS_S = (0.0, 0.05, 0.1, 0.2, 0.4)


def _current_pose(est: RobotEstimator) -> PoseEstimate | None:
    """The pose at the round stamp, or the newest of a few slightly older stamps
    (stamped as such) when the engine's motion does not reach it yet; ``pose`` is read-only."""
    for lag in POSE_LAGS_S:
        try:
            return est.slam.pose(est.tracking.time - lag)
        except SlamError:  # no pose there (yet)
            continue
    return None


def _planar_covariance(engine: SlamEngine, stamp: float) -> FloatArray | None:
    """The pose's 2x2 position covariance where asking for it changes nothing (LIO-SAM)."""
    if engine.name != SlamEngineName.LIO_SAM.value:
        return None
    try:
        factor = engine.pose_marginal([stamp])
    except SlamError:
        return None
    return np.linalg.inv(np.asarray(factor.information, dtype=np.float64))


def _targets(est: RobotEstimator) -> dict[str, tuple[FloatArray, FloatArray]]:
    return {t.target_id: (t.mean, t.covariance) for t in est.target_estimates()}


def _levelled(components: Mapping[str, Mapping[str, object]]) -> dict[str, dict[str, object]]:
    """Give components that only say ``ok``/``reason`` a diagnostic ``level``/``message``."""
    out = {}
    for name, values in components.items():
        v = dict(values)
        if "level" not in v and "ok" in v:
            v["level"] = 0 if v["ok"] else 1
            v.setdefault("message", "ok" if v["ok"] else str(v.get("reason", "degraded")))
        out[name] = v
    return out


@dataclass
class _PublishingSink:
    """An ``EstimateSink`` over a publisher with the Ros2Bridge/Ros1Outputs methods."""

    publisher: Any
    commands: CommandForwarder | None
    cmd_vel_note: str
    path_every: int = 0
    rounds: int = 0
    poses_missing: int = 0
    closed: bool = False
    extra: dict[str, dict[str, object]] = field(default_factory=dict)
    detections: DetectionForwarder | None = None
    #: the ROS 1 bridge's own input counters (component ``ros1_bridge``)
    bridge_counts: Callable[[], dict[str, object]] | None = None

    def estimates(self, stamp: float, est: RobotEstimator) -> None:
        pose = _current_pose(est)
        source = None
        if pose is not None:
            planar = None
            if pose.covariance is not None:
                source = "the engine's pose covariance"
            else:
                planar = _planar_covariance(est.slam, pose.stamp)
                source = None if planar is None else "LIO-SAM's shadow-graph marginal (approx.)"
            self.publisher.publish_pose(pose, planar)
        else:
            self.poses_missing += 1
        self.publisher.publish_targets(stamp, _targets(est))
        self.rounds += 1
        if self.path_every and self.rounds % self.path_every == 1:
            self.publisher.publish_path(est.slam.trajectory())
        self.extra["pose_covariance"] = {
            "level": 0 if source else 1,
            "message": f"published: {source}" if source else POSE_COVARIANCE_NOTE,
            "rounds_without_pose": self.poses_missing,
        }

    def health(self, stamp: float, components: Mapping[str, Mapping[str, object]]) -> None:
        cmd: dict[str, object] = {"message": self.cmd_vel_note}
        if self.commands is not None:
            cmd.update(self.commands.counts)
        extra = dict(self.extra)
        if self.detections is not None:
            extra[self.detections.device] = dict(self.detections.counts)
        if self.bridge_counts is not None:
            extra["ros1_bridge"] = self.bridge_counts()
        self.publisher.publish_health(stamp, {**_levelled(components), **extra, "cmd_vel": cmd})

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.publisher.close()


# ---------------------------------------------------------------------------- lifecycle
@dataclass
class Bridges:
    """The started bridges of one run: their sinks (for ``Outputs``) and their inputs."""

    sinks: list[EstimateSink] = field(default_factory=list)
    commands: CommandForwarder | None = None
    detections: DetectionForwarder | None = None
    #: LIO-SAM's outputs as device ``lio_sam`` (``slam.engine: lio_sam``, after attach_node)
    lio_sam: InputForwarder | None = None
    #: what to close before rospy goes down (the ROS 1 detections subscriber, LIO-SAM link)
    ros1_closers: list[Callable[[], None]] = field(default_factory=list)

    def attach_base(self, base: Any) -> None:
        """Forward cmd_vel to ``base`` from now on (when a bridge takes cmd_vel)."""
        if self.commands is not None:
            self.commands.attach(base)

    def attach_node(
        self, inject: Inject, clock: Callable[[], float], outputs: Any,
        slam: SlamEngine | None = None,
    ) -> None:  # fmt: skip
        """Feed bridge detections and, for ``slam.engine: lio_sam``, LIO-SAM's outputs to
        ``inject`` (``RobotNode.inject``), recorded raw through ``outputs.raw_sink``,
        stamped with ``clock``, from now on."""
        if self.detections is not None:
            self.detections.attach(inject, clock, outputs.raw_sink(self.detections.device))
        if slam is not None and slam.name == SlamEngineName.LIO_SAM.value:
            from bridge.ros1.lio_sam import LioSamEngine
            from bridge.ros1.lio_sam_outputs import LIO_SAM_DEVICE

            if isinstance(slam, LioSamEngine):
                raw = outputs.raw_sink(LIO_SAM_DEVICE)
                self.lio_sam = attach_lio_sam(slam, inject, clock, raw)
                self.ros1_closers.append(slam.close)

    def stop_inputs(self) -> None:
        """No more cmd_vel, detections or LIO-SAM outputs (before the node stops)."""
        for forwarder in (self.commands, self.detections, self.lio_sam):
            if forwarder is not None:
                forwarder.close()

    def close(self) -> None:
        """Close the sinks (idempotent: ``Outputs.close`` may have), ROS 1 inputs, rospy."""
        self.stop_inputs()
        for sink in self.sinks:
            sink.close()
        while self.ros1_closers:
            self.ros1_closers.pop()()
        ros1_shutdown()


def start_bridges(config: RobotConfig, source: str | Path = "<config>") -> Bridges:
    """Start what ``config.bridge`` asks for; ``attach_base`` once the base driver is open."""
    check_bridges(config, source)
    b = config.bridge
    bridges = Bridges()
    takes_commands = bool(config.devices.base) and not config.drive
    note = (
        "forwarded to the base" if takes_commands
        else "not used: the config has a drive script" if config.drive
        else "not used: the config has no base"
    )  # fmt: skip
    if b.ros2:
        from bridge.ros2.publisher import Ros2Bridge, Ros2Frames

        commands = CommandForwarder() if takes_commands else None
        detections = DetectionForwarder(config.id, ROS2_DETECTIONS)
        publisher = Ros2Bridge(
            b.ros2_namespace or f"/{config.id}",
            on_cmd_vel=commands,
            on_detection=detections,
            frames=Ros2Frames(
                odom=f"{config.id}/odom",
                base=f"{config.id}/base_link",
                detection=f"{config.id}/base_link_enu",
            ),
            node_name=f"fieldstack_{config.id}",
        )
        bridges.commands, bridges.detections = commands, detections
        bridges.sinks.append(_PublishingSink(publisher, commands, note, detections=detections))
    if b.ros1:
        assert b.ros1_master_uri is not None  # check_bridges
        ros1_node(b.ros1_master_uri, config.id)
        from bridge.ros1.inputs import Ros1DetectionInput
        from bridge.ros1.outputs import Ros1Outputs

        namespace = b.ros1_namespace or f"/{config.id}"
        outputs = Ros1Outputs(
            namespace, odom_frame=f"{config.id}/odom", base_frame=f"{config.id}/base_link"
        )
        detections = DetectionForwarder(config.id, ROS1_DETECTIONS)
        subscriber = Ros1DetectionInput(namespace, f"{config.id}/base_link_enu", detections)
        bridges.detections = detections
        bridges.ros1_closers.append(subscriber.close)
        bridges.sinks.append(
            _PublishingSink(
                outputs, None, "not subscribed on ROS 1", PATH_EVERY_ROUNDS,
                detections=detections, bridge_counts=subscriber.counts,
            )
        )  # fmt: skip
    return bridges
