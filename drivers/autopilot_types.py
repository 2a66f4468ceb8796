"""Value types and the exception hierarchy of the autopilot driver (``drivers.autopilot``).

Signing follows hardware-protocols.md 5.4; rate outcomes 5.2; the health counters 5.6.
"""

from __future__ import annotations

from dataclasses import dataclass


class AutopilotError(Exception):
    """Base of every error the autopilot driver raises."""


class AutopilotConfigError(AutopilotError, ValueError):
    """The device string or an option is invalid."""


class AutopilotConnectionError(AutopilotError):
    """The link could not be opened or failed while in use."""


class AutopilotTimeoutError(AutopilotError):
    """An awaited heartbeat did not arrive in time."""


class AutopilotClosedError(AutopilotError):
    """The driver was used after ``close()``."""


class AutopilotReadOnlyError(AutopilotError):
    """Something was to be sent on a replayed capture."""


@dataclass(frozen=True, slots=True)
class SigningConfig:
    """MAVLink 2 signing (hardware-protocols.md 5.4): 32-byte key, our link id."""

    secret_key: bytes
    link_id: int = 0
    require_signed: bool = True

    def __post_init__(self) -> None:
        if len(self.secret_key) != 32:
            raise AutopilotConfigError("MAVLink signing keys are 32 bytes")
        if not 0 <= self.link_id <= 255:
            raise AutopilotConfigError("link_id must be within 0..255")


@dataclass(frozen=True, slots=True)
class RateResult:
    """Outcome of one rate request: ``"accepted"`` or ``"stream_fallback"``."""

    message: str
    hz: float
    outcome: str
    ack_result: int | None


@dataclass(frozen=True)
class AutopilotHealth:
    """Counters and flags of a link; ``rejected`` keys name why inputs were dropped."""

    heartbeat_ok: bool
    last_heartbeat_age: float | None
    heartbeats: int
    heartbeat_losses: int
    bad_data: int
    seq_gaps: int
    lost_messages: int
    received: dict[str, int]
    decoded: dict[str, int]
    rejected: dict[str, int]
    stamp_sources: dict[str, int]


#: Legacy stream group of each message (ArduPilot Rover, hardware-protocols.md 5.2).
STREAM_OF_MESSAGE = {
    "RAW_IMU": 1, "SCALED_IMU": 1, "SCALED_IMU2": 1, "HIGHRES_IMU": 1,
    "GPS_RAW_INT": 2, "ATTITUDE": 10, "ATTITUDE_QUATERNION": 10, "SYSTEM_TIME": 12,
}  # fmt: skip
_BAD_DATA_REASONS = (
    ("Bad prefix", "garbage"), ("invalid MAVLink CRC", "crc"), ("Invalid signature", "signature"),
    ("invalid incompat_flags", "incompat_flags"), ("message length", "length"),
)  # fmt: skip


def classify_bad_data(reason: str) -> str:
    """Counter key of a pymavlink BAD_DATA reason."""
    return next((key for text, key in _BAD_DATA_REASONS if text in reason), "other")
