"""Build the configured SLAM engine (``slam.engine`` of a launch config).

Engine parameters (``slam.params``) are the fields of the engine's own config
dataclass, given by name; an unknown name is a ``ConfigError`` that lists the
known ones, so a typo cannot silently fall back to a default. The lidar-inertial
engine defers its keyframe registrations here (``defer_registration`` true unless the
config says otherwise): the robot node runs them in a worker process
(``field.slam_worker``) and ``field replay`` where the journal says. ``lio_sam`` is an
external ROS 1 process reached through ``bridge.ros1`` (``field.bridges.start_lio_sam``:
it needs ``bridge.ros1_master_uri`` and ``slam.datum``, and refuses ``bridge.ros2``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from estimation.geodesy import LocalTangentPlane
from estimation.slam.base import SlamEngine
from field.config import BridgeConfig, ConfigError, Datum, SlamConfig, SlamEngineName


def _datum(datum: Datum | None) -> LocalTangentPlane | None:
    if datum is None:
        return None
    return LocalTangentPlane(datum.latitude_deg, datum.longitude_deg, datum.altitude_m)


def _build(cls: type, params: dict[str, Any], fixed: dict[str, Any], source: str | Path) -> Any:
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(params) - known)
    if unknown:
        raise ConfigError(
            source,
            f"slam.params.{unknown[0]}",
            f"not a parameter of {cls.__name__}",
            f"use one of: {', '.join(sorted(known - set(fixed)))}",
        )
    try:
        return cls(**{**params, **fixed})
    except (TypeError, ValueError) as exc:
        raise ConfigError(source, "slam.params", str(exc), "check the values' types") from None


def make_slam_engine(
    config: SlamConfig,
    source: str | Path = "<config>",
    *,
    bridge: BridgeConfig | None = None,
    robot_id: str = "robot",
    full_history: bool = False,
) -> SlamEngine:
    """The engine named by ``config.engine`` with its parameters (``bridge`` and
    ``robot_id``: the ROS 1 master and namespace of ``lio_sam``; ``full_history``: no
    sliding window whatever the parameters say, for the centralized reference)."""
    datum = _datum(config.datum)
    pose = config.initial_pose
    if config.engine is SlamEngineName.WHEEL_GPS:
        from estimation.slam.wheel_gps import WheelGpsConfig, WheelGpsEngine

        if datum is None:
            raise ConfigError(source, "slam.datum", "missing", "give the fleet's datum")
        fixed: dict[str, Any] = {"datum": datum, **({"window_s": None} if full_history else {})}
        if pose is not None:
            fixed["initial_pose"] = tuple(pose)
        return WheelGpsEngine(_build(WheelGpsConfig, dict(config.params), fixed, source))
    if config.engine is SlamEngineName.LIDAR_INERTIAL:
        from estimation.slam.lidar_inertial import LidarInertialEngine, LioConfig

        fixed = {"datum": datum}
        if pose is not None:
            fixed["initial_position"] = (pose[0], pose[1], 0.0)
            fixed["initial_yaw"] = pose[2]
        params = {"defer_registration": True, **config.params}  # the node's worker runs them
        if full_history:
            params["window_s"] = None
        return LidarInertialEngine(_build(LioConfig, params, fixed, source))
    if config.engine is SlamEngineName.LIO_SAM:
        from field.bridges import start_lio_sam

        return start_lio_sam(config, bridge or BridgeConfig(), robot_id, source)
    raise ConfigError(
        source,
        "slam.engine",
        f"{config.engine.value} is the linear testbed engine, for tests only",
        "use lidar_inertial or wheel_gps",
    )
