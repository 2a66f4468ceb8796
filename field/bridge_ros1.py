"""ROS 1 in a robot run: the process's rospy node and ``slam.engine: lio_sam`` (bridge/ros1).

``start_lio_sam`` builds ``bridge.ros1.lio_sam.LioSamEngine`` with a ROS 1 link to an
external LIO-SAM on ``bridge.ros1_master_uri`` (called by ``field.engines``);
``attach_lio_sam`` then makes LIO-SAM's outputs the run's device ``lio_sam``: recorded
raw (their ROS 1 bytes) and injected into the node's queue, so the engine applies them
in journal order (``bridge.ros1.lio_sam_outputs``). ``replay_lio_sam`` builds the same
engine without ROS for ``field replay``: it sends nothing and needs no master.
"""

from __future__ import annotations

import dataclasses
import os
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from drivers.raw import RawSink
from estimation.geodesy import LocalTangentPlane
from estimation.slam.base import SlamEngine
from field.bridge_inputs import Inject, InputForwarder
from field.config import BridgeConfig, ConfigError, SlamConfig

if TYPE_CHECKING:
    from bridge.ros1.lio_sam import LioSamEngine, LioSamLink


class BridgeError(RuntimeError):
    """A configured bridge could not start (middleware missing, master unreachable)."""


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


def _params(slam: SlamConfig, source: str | Path) -> LioSamParams:
    """``slam.params`` validated; ``ConfigError`` names the key (no ROS imported)."""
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
        return LioSamParams(**slam.params)
    except TypeError as exc:
        raise ConfigError(source, "slam.params", str(exc), "check the values") from None


def _build(slam: SlamConfig, params: LioSamParams, link: LioSamLink | None) -> LioSamEngine:
    from bridge.ros1.lio_sam import LioSamEngine
    from bridge.ros1.lio_sam_gating import GateParams

    d = slam.datum
    assert d is not None  # _params
    return LioSamEngine(
        LocalTangentPlane(d.latitude_deg, d.longitude_deg, d.altitude_m),
        link,
        GateParams(params.gps_cov_threshold, params.pose_cov_threshold, params.use_gps_elevation),
        params.max_extrapolation_s,
    )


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
    params = _params(slam, source)
    ros1_node(bridge.ros1_master_uri, robot_id)
    from bridge.ros1.lio_sam_link import Ros1LioSamLink

    namespace = params.namespace if params.namespace is not None else robot_id
    link = Ros1LioSamLink(namespace, queue_size=params.queue_size)
    waited = threading.Event()
    for _ in range(int(params.connect_timeout_s / 0.05)):
        if link.connected():
            break
        waited.wait(0.05)
    if params.connect_timeout_s > 0 and not link.connected():
        link.close()
        raise BridgeError(
            f"LIO-SAM did not subscribe to /{namespace.strip('/')}/points_raw, imu_correct "
            f"and odometry/gps within {params.connect_timeout_s} s on {bridge.ros1_master_uri}; "
            "is it running with that namespace?"
        )
    return _build(slam, params, link)


def replay_lio_sam(slam: SlamConfig, source: str | Path = "<config>") -> SlamEngine:
    """The ``LioSamEngine`` of a recorded run, without ROS: it sends nothing, and is fed
    LIO-SAM's recorded outputs (device ``lio_sam``) by ``field replay``."""
    return _build(slam, _params(slam, source), None)


def attach_lio_sam(
    engine: LioSamEngine, inject: Inject, clock: Callable[[], float], raw_sink: RawSink | None
) -> InputForwarder | None:
    """Make LIO-SAM's outputs device ``lio_sam`` of the node (``None`` without a link)."""
    from bridge.ros1.lio_sam_link import Ros1LioSamLink
    from bridge.ros1.lio_sam_outputs import LIO_SAM_DEVICE, decode_output

    link = engine.link
    if not isinstance(link, Ros1LioSamLink):
        return None
    forwarder = InputForwarder(LIO_SAM_DEVICE, decode_output)
    forwarder.attach(inject, clock, raw_sink)
    link.attach(forwarder.forward)
    return forwarder
