"""Open the drivers a launch config names, live or from a recording.

Every driver is configured by its URL (``devices.<kind>``) and shaped like a
python-can bus (``recv(timeout)``, ``close()``, ``health()``). Live drivers get the
node's clock and a raw tap (``drivers.raw.RawSink``) that feeds the run log; replayed
drivers get the recorded ``(channel, stamp, bytes)`` frames back (``field replay``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any, Protocol

from drivers.raw import RawSink

DEVICE_KINDS = ("base", "autopilot", "lidar", "detections")
#: the bridge-fed devices of the ROS 2 / ROS 1 ``detections`` topics (replay only, no
#: live driver; field/bridge_inputs.py)
ROS2_DETECTIONS = "ros2_detections"
ROS1_DETECTIONS = "ros1_detections"

#: Message rates the node asks of an autopilot (Hz): IMU at the rate the lidar-inertial
#: engine integrates, GPS and attitude as SITL streams them (hardware-protocols.md §5.2).
AUTOPILOT_RATES = {
    "HIGHRES_IMU": 200.0,
    "GPS_RAW_INT": 10.0,
    "ATTITUDE_QUATERNION": 50.0,
    "SYSTEM_TIME": 1.0,
}


class Driver(Protocol):
    def recv(self, timeout: float | None = None) -> Any: ...

    def close(self) -> None: ...

    def health(self) -> Any: ...


class DeviceError(RuntimeError):
    """A device could not be opened; names the device and its URL."""


def open_device(
    kind: str,
    url: str,
    clock: Callable[[], float],
    raw_sink: RawSink | None,
    robot_id: str,
) -> Driver:
    """The live driver of ``kind`` at ``url``."""
    try:
        if kind == "base":
            from drivers.husky_base import HuskyBase

            return HuskyBase(url, clock, raw_sink=raw_sink)
        if kind == "autopilot":
            from drivers.autopilot import Autopilot

            return Autopilot(url, clock, raw_sink=raw_sink)
        if kind == "lidar":
            from drivers.velodyne import VelodyneDriver

            return VelodyneDriver(url, clock, raw_sink=raw_sink)
        if kind == "detections":
            from drivers.detections import DetectionBus
            from field.latency import wall

            return DetectionBus(url, clock=clock, robot_id=robot_id, raw_sink=raw_sink, wall=wall)
    except Exception as exc:  # every driver raises its own typed error: name the device
        raise DeviceError(f"cannot open {kind} at {url!r}: {exc}") from exc
    raise DeviceError(f"unknown device kind {kind!r}; known: {', '.join(DEVICE_KINDS)}")


def prepare_device(kind: str, driver: Driver, stopped: Callable[[], bool]) -> None:
    """Device set-up that needs the device talking (run in its reader thread).

    An autopilot is asked for ``AUTOPILOT_RATES`` once its heartbeat arrives (which
    under a held sim clock happens only when time runs); retried until it answers.
    """
    if kind != "autopilot" or getattr(driver, "prepares_itself", False):
        return  # (a field.device_host.HostedDriver: its child prepares the driver)
    from drivers.autopilot_types import AutopilotTimeoutError

    while not stopped():
        try:
            driver.request_message_rates(AUTOPILOT_RATES)  # type: ignore[attr-defined]
            return
        except AutopilotTimeoutError:
            continue  # no heartbeat yet: the wait is bounded, try again


def replay_device(kind: str, frames: Iterable[tuple[str, float, bytes]], robot_id: str) -> Driver:
    """A driver of ``kind`` that re-decodes recorded frames (sends nothing)."""
    if kind == "base":
        from drivers.husky_base import HuskyBase

        return HuskyBase.from_recording(frames)
    if kind == "autopilot":
        from drivers.autopilot import Autopilot

        return Autopilot.from_recording(frames)
    if kind == "lidar":
        from drivers.velodyne import VelodyneDriver

        return VelodyneDriver.from_recording(frames)
    if kind in ("detections", ROS2_DETECTIONS, ROS1_DETECTIONS):
        from drivers.detections import DetectionBus

        return DetectionBus.from_recording(frames, robot_id=robot_id)
    known = ", ".join((*DEVICE_KINDS, ROS2_DETECTIONS, ROS1_DETECTIONS))
    raise DeviceError(f"unknown device kind {kind!r}; known: {known}")
