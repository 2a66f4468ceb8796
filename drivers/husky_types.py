"""Configuration, URL parsing, errors and the replay bus of ``drivers.husky_base``.

Split out of the driver module to keep each file to one job; ``drivers.husky_base``
re-exports every public name. The replay bus serves frames recorded by a ``raw_sink``
(``drivers.raw``, ``drivers.can_frame``) and refuses to send.
"""

from __future__ import annotations

from dataclasses import dataclass

import can

from drivers import can_frame, lynx
from drivers.kinematics import A300, SkidSteerKinematics
from drivers.raw import Recording


class HuskyBaseError(Exception):
    """Base of the driver's errors."""


class HuskyConfigError(HuskyBaseError, ValueError):
    """A bad URL or configuration value."""


class HuskyBusError(HuskyBaseError):
    """The CAN bus could not be opened, read or written."""


class HuskyClosedError(HuskyBaseError):
    """The driver was used after ``close``."""


class HuskyReplayError(HuskyBaseError):
    """Something was to be sent by a driver replaying a recording."""


class ReplayCanBus:
    """The bus of a replayed driver: recorded frames in order, never sends."""

    def __init__(self, recording: Recording) -> None:
        self.recording = recording

    def recv(self, timeout: float | None = None) -> can.Message | None:
        frame = self.recording.take()
        if frame is None:
            return None
        try:
            return can_frame.unpack(frame.data, frame.stamp)
        except can_frame.CanFrameError as exc:
            raise HuskyReplayError(f"bad recorded CAN frame at {frame.stamp}: {exc}") from exc

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        raise HuskyReplayError("a replayed Husky base sends nothing")

    def shutdown(self) -> None:
        return None


@dataclass(frozen=True)
class HuskyBaseConfig:
    feedback_hz: float = 50.0
    silent_periods: int = 5
    watchdog_timeout_s: float = 0.25
    stream_hz: float = 20.0  # 0: no thread, the caller's command rate is the stream
    health_period_s: float = 1.0
    max_wheel_speed_rad_s: float = 12.0
    reset_tolerance_rad: float = 0.1
    joints: tuple[lynx.Joint, ...] = lynx.A300_JOINTS
    kinematics: SkidSteerKinematics = A300

    def __post_init__(self) -> None:
        if self.feedback_hz <= 0 or self.silent_periods < 1 or self.stream_hz < 0:
            raise HuskyConfigError("feedback_hz > 0, silent_periods >= 1, stream_hz >= 0")
        if self.watchdog_timeout_s <= 0 or self.health_period_s <= 0:
            raise HuskyConfigError("watchdog_timeout_s and health_period_s must be > 0")
        if self.max_wheel_speed_rad_s <= 0 or self.reset_tolerance_rad <= 0:
            raise HuskyConfigError("max_wheel_speed_rad_s and reset_tolerance_rad > 0")

    @property
    def silent_after_s(self) -> float:
        return self.silent_periods / self.feedback_hz


def parse_url(url: str) -> tuple[str, str]:
    """``interface:channel`` -> (interface, channel); the channel may hold colons."""
    interface, sep, channel = url.partition(":")
    if not sep or not interface or not channel:
        raise HuskyConfigError(f"CAN URL must be 'interface:channel', got {url!r}")
    if interface not in can.VALID_INTERFACES:
        raise HuskyConfigError(f"unknown python-can interface {interface!r} in {url!r}")
    return interface, channel
