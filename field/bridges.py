"""The ROS bridges of one robot run (``bridge:`` of a launch config; bridge/ros2, bridge/ros1).

- ``bridge.ros2``: a ``bridge.ros2.publisher.Ros2Bridge`` node under ``bridge.ros2_namespace``
  (default ``/<robot>``) gets, at every fusion round close, the SLAM pose
  (``slam/odometry``), the target estimates with their covariance (``targets/estimates``)
  and 95 % ellipses (``targets/markers``) and the run's health (``/diagnostics``). Its
  ``cmd_vel`` goes to the base driver (``command_velocity``) when the config has a base
  and no ``drive`` script; otherwise ``cmd_vel`` is counted and not used. TF is not
  published with the PyPI wheels (no ``tf2_msgs`` wheel); the diagnostics say so.
- ``bridge.ros1``: ``bridge.ros1.outputs.Ros1Outputs`` on the ROS 1 master at
  ``bridge.ros1_master_uri``: the same outputs plus ``slam/path`` and ``/tf``.
- ``slam.engine: lio_sam``: ``bridge.ros1.lio_sam.LioSamEngine`` against an external
  LIO-SAM on that master (``start_lio_sam``, called by ``field.engines``).

One process uses ROS 1 or ROS 2, never both (``bridge.ros1.ros1_path``): ``check_bridges``
refuses such a config with a ``ConfigError`` naming both keys. Frames are prefixed by the
robot id (``<robot>/odom``, ``<robot>/base_link``) so robots can share ``map`` and ``/tf``.

SLAM pose covariance: the in-process engines' ``pose_marginal`` adds pose nodes (and an
iSAM2 update) at the stamps it is asked about, which would change the estimates and
break ``field replay``; so the bridges publish their pose with ``UNKNOWN_VARIANCE`` and
the diagnostics say so. LIO-SAM's marginal is read-only (shadow graph) and is published.
"""

from __future__ import annotations

import dataclasses
import os
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from estimation.geodesy import LocalTangentPlane
from estimation.slam.base import SlamEngine, SlamError
from estimation.types import FloatArray, PoseEstimate
from field.bridge_inputs import CommandForwarder, DetectionForwarder, Inject
from field.config import BridgeConfig, ConfigError, RobotConfig, SlamConfig, SlamEngineName
from field.devices import ROS2_DETECTIONS
from field.outputs import EstimateSink

if TYPE_CHECKING:
    from field.estimator import RobotEstimator

#: rounds between two ``slam/path`` messages on ROS 1 (a trajectory can be long)
PATH_EVERY_ROUNDS = 10
POSE_COVARIANCE_NOTE = "slam/odometry pose covariance unknown: pose_marginal would add nodes"


class BridgeError(RuntimeError):
    """A configured bridge could not start (middleware missing, master unreachable)."""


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

    def estimates(self, stamp: float, est: RobotEstimator) -> None:
        pose = _current_pose(est)
        if pose is not None:
            self.publisher.publish_pose(pose, _planar_covariance(est.slam, pose.stamp))
        else:
            self.poses_missing += 1
        self.publisher.publish_targets(stamp, _targets(est))
        self.rounds += 1
        if self.path_every and self.rounds % self.path_every == 1:
            self.publisher.publish_path(est.slam.trajectory())
        covariance_known = est.slam.name == SlamEngineName.LIO_SAM.value
        self.extra["pose_covariance"] = {
            "level": 0 if covariance_known else 1,
            "message": "published" if covariance_known else POSE_COVARIANCE_NOTE,
            "rounds_without_pose": self.poses_missing,
        }

    def health(self, stamp: float, components: Mapping[str, Mapping[str, object]]) -> None:
        cmd: dict[str, object] = {"message": self.cmd_vel_note}
        if self.commands is not None:
            cmd.update(self.commands.counts)
        extra = dict(self.extra)
        if self.detections is not None:
            extra[self.detections.device] = dict(self.detections.counts)
        self.publisher.publish_health(stamp, {**_levelled(components), **extra, "cmd_vel": cmd})

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.publisher.close()


# ---------------------------------------------------------------------------- ROS 1
_ros1_lock = threading.Lock()
_ros1_master: str | None = None


def ros1_node(master_uri: str, robot_id: str) -> None:
    """Init this process's rospy node on ``master_uri`` once (idempotent, same master)."""
    global _ros1_master
    from bridge.ros1.ros1_path import Ros1UnavailableError, enable_ros1

    with _ros1_lock:
        if _ros1_master is not None:
            if _ros1_master != master_uri:
                raise BridgeError(f"rospy is already on {_ros1_master}, not {master_uri}")
            return
        try:
            enable_ros1()
        except Ros1UnavailableError as err:
            raise BridgeError(str(err)) from err
        import rosgraph
        import rospy

        if not rosgraph.Master("/fieldstack", master_uri=master_uri).is_online():
            raise BridgeError(f"no ROS 1 master at {master_uri} (bridge.ros1_master_uri)")
        os.environ["ROS_MASTER_URI"] = master_uri
        rospy.init_node(f"fieldstack_{robot_id}", disable_signals=True)
        _ros1_master = master_uri


def ros1_shutdown() -> None:
    """Shut this process's rospy node down (after which it cannot be started again)."""
    global _ros1_master
    with _ros1_lock:
        if _ros1_master is None:
            return
        import rospy

        rospy.signal_shutdown("field run stopped")
        _ros1_master = None


@dataclass(frozen=True)
class LioSamParams:
    """``slam.params`` of ``slam.engine: lio_sam`` (LIO-SAM's own params.yaml keys in
    brackets; bridge/ros1/README.md)."""

    #: the robot namespace LIO-SAM's topics live under (default: the robot id)
    namespace: str | None = None
    gps_cov_threshold: float = 2.0  # gpsCovThreshold, m²
    pose_cov_threshold: float = 25.0  # poseCovThreshold, m²
    use_gps_elevation: bool = False  # useGpsElevation
    max_extrapolation_s: float = 1.0
    queue_size: int = 50
    #: wait this long (wall s) for LIO-SAM to subscribe to cloud, IMU and GPS; 0: do not
    connect_timeout_s: float = 10.0


def start_lio_sam(
    slam: SlamConfig, bridge: BridgeConfig, robot_id: str, source: str | Path = "<config>"
) -> SlamEngine:
    """``LioSamEngine`` on ``bridge.ros1_master_uri``; ``ConfigError`` for missing settings,
    ``BridgeError`` when ROS 1 or LIO-SAM cannot be reached."""
    if bridge.ros2:
        raise ConfigError(
            source, "bridge.ros2",
            "slam.engine lio_sam talks ROS 1, which cannot share a process with bridge.ros2",
            "set bridge.ros2: false (use bridge.ros1) or choose another slam.engine",
        )  # fmt: skip
    if not bridge.ros1_master_uri:
        raise ConfigError(
            source, "bridge.ros1_master_uri", "missing, but slam.engine lio_sam needs the ROS 1 "
            "master LIO-SAM runs on", "set it, e.g. http://127.0.0.1:11311",
        )  # fmt: skip
    if slam.datum is None:
        raise ConfigError(
            source, "slam.datum", "missing, but lio_sam sends GPS fixes as ENU about it",
            "give the fleet's datum (latitude_deg, longitude_deg, altitude_m)",
        )  # fmt: skip
    known = {f.name for f in dataclasses.fields(LioSamParams)}
    unknown = sorted(set(slam.params) - known)
    if unknown:
        raise ConfigError(
            source, f"slam.params.{unknown[0]}", "not a parameter of lio_sam",
            f"use one of: {', '.join(sorted(known))}",
        )  # fmt: skip
    try:
        params = LioSamParams(**slam.params)
    except TypeError as exc:
        raise ConfigError(source, "slam.params", str(exc), "check the values") from None
    ros1_node(bridge.ros1_master_uri, robot_id)
    from bridge.ros1.lio_sam import LioSamEngine
    from bridge.ros1.lio_sam_gating import GateParams

    d = slam.datum
    namespace = params.namespace if params.namespace is not None else robot_id
    engine = LioSamEngine(
        LocalTangentPlane(d.latitude_deg, d.longitude_deg, d.altitude_m),
        namespace=namespace,
        gate=GateParams(
            params.gps_cov_threshold, params.pose_cov_threshold, params.use_gps_elevation
        ),
        max_extrapolation_s=params.max_extrapolation_s,
        queue_size=params.queue_size,
    )
    waited = threading.Event()
    for _ in range(int(params.connect_timeout_s / 0.05)):
        if engine.connected():
            break
        waited.wait(0.05)
    if params.connect_timeout_s > 0 and not engine.connected():
        engine.close()
        raise BridgeError(
            f"LIO-SAM did not subscribe to /{namespace.strip('/')}/points_raw, imu_correct "
            f"and odometry/gps within {params.connect_timeout_s} s on {bridge.ros1_master_uri}; "
            "is it running with that namespace?"
        )
    return engine


# ---------------------------------------------------------------------------- lifecycle
@dataclass
class Bridges:
    """The started bridges of one run: their sinks (for ``Outputs``) and cmd_vel input."""

    sinks: list[EstimateSink] = field(default_factory=list)
    commands: CommandForwarder | None = None
    detections: DetectionForwarder | None = None

    def attach_base(self, base: Any) -> None:
        """Forward cmd_vel to ``base`` from now on (when a bridge takes cmd_vel)."""
        if self.commands is not None:
            self.commands.attach(base)

    def attach_node(self, inject: Inject, clock: Callable[[], float], outputs: Any) -> None:
        """Feed bridge detections to ``inject`` (``RobotNode.inject``), recorded raw through
        ``outputs.raw_sink``, stamped with ``clock``, from now on."""
        if self.detections is not None:
            self.detections.attach(inject, clock, outputs.raw_sink(self.detections.device))

    def stop_inputs(self) -> None:
        """No more cmd_vel or detections (before the node closes its drivers)."""
        if self.commands is not None:
            self.commands.close()
        if self.detections is not None:
            self.detections.close()

    def close(self) -> None:
        """Close the sinks (idempotent: ``Outputs.close`` may have) and rospy."""
        self.stop_inputs()
        for sink in self.sinks:
            sink.close()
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
        from bridge.ros1.outputs import Ros1Outputs

        outputs = Ros1Outputs(
            config.id, odom_frame=f"{config.id}/odom", base_frame=f"{config.id}/base_link"
        )
        bridges.sinks.append(
            _PublishingSink(outputs, None, "not subscribed on ROS 1", PATH_EVERY_ROUNDS)
        )
    return bridges
