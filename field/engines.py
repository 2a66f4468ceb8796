"""Build the configured SLAM engine (``slam.engine`` of a launch config).

Engine parameters (``slam.params``) are the fields of the engine's own config
dataclass, given by name; an unknown name is a ``ConfigError`` that lists the
known ones, so a typo cannot silently fall back to a default. The lidar-inertial
engine defers its keyframe registrations here (``defer_registration`` true unless the
config says otherwise): the robot node runs them in a worker process
(``field.slam_worker``) and ``field replay`` where the journal says. A parameter that is
itself a dataclass (``imu``, ``registration``, ``wheel``, ``noise``) is given as a mapping
of its fields. ``effective_slam_config`` fills every parameter the config leaves out with
the engine's default: the run directory's ``config.yaml`` records that, so a replay
builds the engine the run had even after a default changed. ``lio_sam`` is an
external ROS 1 process reached through ``bridge.ros1`` (``field.bridges.start_lio_sam``:
it needs ``bridge.ros1_master_uri`` and ``slam.datum``, and refuses ``bridge.ros2``).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path
from typing import Any

import numpy as np

from estimation.geodesy import LocalTangentPlane
from estimation.slam.base import SlamEngine
from field.config import BridgeConfig, ConfigError, Datum, SlamConfig, SlamEngineName


def _datum(datum: Datum | None) -> LocalTangentPlane | None:
    if datum is None:
        return None
    return LocalTangentPlane(datum.latitude_deg, datum.longitude_deg, datum.altitude_m)


def _build(cls: type, params: dict[str, Any], fixed: dict[str, Any], source: str | Path,
           key: str = "slam.params") -> Any:
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(params) - known)
    if unknown:
        raise ConfigError(
            source,
            f"{key}.{unknown[0]}",
            f"not a parameter of {cls.__name__}",
            f"use one of: {', '.join(sorted(known - set(fixed)))}",
        )
    hints = typing.get_type_hints(cls)
    values = dict(params)
    for name, value in params.items():
        options = _options(hints[name])
        nested = [k for k in options if dataclasses.is_dataclass(k)]
        if nested and isinstance(value, dict):
            values[name] = _build(nested[0], value, {}, source, f"{key}.{name}")
        elif isinstance(value, list) and any(k is tuple or typing.get_origin(k) is tuple
                                             for k in options):
            values[name] = _tuples(value)
    try:
        return cls(**{**values, **fixed})
    except (TypeError, ValueError) as exc:
        raise ConfigError(source, key, str(exc), "check the values' types") from None


def _options(kind: Any) -> tuple[Any, ...]:
    """The types a field may hold: ``A | B | None`` (or ``Optional[A]``) → (A, B)."""
    if isinstance(kind, types.UnionType) or typing.get_origin(kind) is typing.Union:
        return tuple(k for k in typing.get_args(kind) if k is not type(None))
    return (kind,)


def _tuples(value: Any) -> Any:
    """A YAML list as the tuple (of tuples) a dataclass field holds."""
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def _plain(value: Any) -> Any:
    """A dataclass field's value as YAML data (tuples as lists, dataclasses as mappings,
    numpy scalars as Python numbers)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _engine_config(
    config: SlamConfig, source: str | Path, full_history: bool
) -> tuple[Any, set[str]]:
    """The engine's config dataclass for ``config`` and the names set from outside
    ``slam.params``: the datum, and the initial pose when ``slam.initial_pose`` gives it
    (one given in ``slam.params`` instead is a parameter like any other)."""
    datum = _datum(config.datum)
    pose = config.initial_pose
    if config.engine is SlamEngineName.WHEEL_GPS:
        from estimation.slam.wheel_gps import WheelGpsConfig

        if datum is None:
            raise ConfigError(source, "slam.datum", "missing", "give the fleet's datum")
        fixed: dict[str, Any] = {"datum": datum, **({"window_s": None} if full_history else {})}
        if pose is not None:
            fixed["initial_pose"] = tuple(pose)
        return _build(WheelGpsConfig, dict(config.params), fixed, source), set(fixed)
    from estimation.slam.lidar_inertial import LioConfig

    fixed = {"datum": datum}
    if pose is not None:
        fixed["initial_position"] = (pose[0], pose[1], 0.0)
        fixed["initial_yaw"] = pose[2]
    params = {"defer_registration": True, **config.params}  # the node's worker runs them
    if full_history:  # the reference: every node kept, every keyframe registered inline
        params.update(window_s=None, defer_registration=False)
    return _build(LioConfig, params, fixed, source), set(fixed)


def effective_slam_config(config: SlamConfig, source: str | Path = "<config>") -> SlamConfig:
    """``config`` with every engine parameter in ``params``: those it gives and the
    engine's defaults for the rest (``lio_sam``'s parameters are LIO-SAM's own: as given)."""
    if config.engine not in (SlamEngineName.WHEEL_GPS, SlamEngineName.LIDAR_INERTIAL):
        return config
    engine_config, outside = _engine_config(config, source, full_history=False)
    params = {
        name: _plain(value)
        for name, value in dataclasses.asdict(engine_config).items()
        if name not in outside
    }
    return config.model_copy(update={"params": params})


def unrecorded_params(config: SlamConfig, source: str | Path = "<config>") -> list[str]:
    """The engine parameters ``config.params`` leaves to the engine's defaults, as dotted
    paths (``window_s``, ``noise.k_ds``): none in a run directory's effective config,
    some in one written before run directories recorded them."""

    def missing(full: dict[str, Any], given: dict[str, Any], prefix: str) -> list[str]:
        out = []
        for name, value in full.items():
            if name not in given:
                out.append(prefix + name)
            elif isinstance(value, dict) and isinstance(given[name], dict):
                out += missing(value, given[name], f"{prefix}{name}.")
        return out

    return missing(effective_slam_config(config, source).params, dict(config.params), "")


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
    sliding window and no deferred keyframe registration whatever the parameters say,
    for the centralized reference: it has no job worker, so a deferred registration
    would never run and its scan-matching factor would be missing)."""
    if config.engine is SlamEngineName.WHEEL_GPS:
        from estimation.slam.wheel_gps import WheelGpsEngine

        return WheelGpsEngine(_engine_config(config, source, full_history)[0])
    if config.engine is SlamEngineName.LIDAR_INERTIAL:
        from estimation.slam.lidar_inertial import LidarInertialEngine

        return LidarInertialEngine(_engine_config(config, source, full_history)[0])
    if config.engine is SlamEngineName.LIO_SAM:
        from field.bridges import start_lio_sam

        return start_lio_sam(config, bridge or BridgeConfig(), robot_id, source)
    raise ConfigError(
        source,
        "slam.engine",
        f"{config.engine.value} is the linear testbed engine, for tests only",
        "use lidar_inertial or wheel_gps",
    )
