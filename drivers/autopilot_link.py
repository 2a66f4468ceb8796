"""Links of the autopilot driver: ``pymavlink.mavutil`` connections and the replay link.

``open_link`` opens what hardware-protocols.md 5.5 lists (UDP, TCP, serial, a .tlog) and
always speaks MAVLink 2 with robust parsing. ``ReplayLink`` stands in for a connection
when ``drivers.autopilot.Autopilot`` replays a raw recording (``drivers.raw``): ``recv``
hands out the recorded chunks in order (advancing the recording's clock), ``select``
says whether any are left, and every write raises ``AutopilotReadOnlyError``.

Signing in replay: pymavlink seeds a new stream's replay-protection timestamp from wall
time; a replay seeds it with 0 instead, so recorded signatures verify as they did live.
(One difference: a *new* stream whose first timestamp was more than a minute older than
the live link's start is rejected live and accepted in replay.)
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from drivers.autopilot_types import (
    AutopilotConfigError,
    AutopilotConnectionError,
    AutopilotReadOnlyError,
)
from drivers.raw import Recording

_LINK_PREFIXES = ("udpin:", "udpout:", "udp:", "tcp:", "tcpin:")


def _speak_mavlink2(conn: Any, source_system: int, source_component: int) -> Any:
    # Always speak MAVLink 2 (it parses v1 frames too), without touching MAVLINK20.
    conn.mav = mavlink2.MAVLink(conn, srcSystem=source_system, srcComponent=source_component)
    conn.mav.robust_parsing = True
    return conn


def open_link(device: str, baud: int, source_system: int, source_component: int) -> Any:
    """A mavutil connection for ``device`` (a link URL, a serial device or a .tlog)."""
    if device.lower().endswith(".tlog"):
        if not Path(device).is_file():
            raise AutopilotConnectionError(f"no such capture: {device}")
        target = device
    elif device.startswith(_LINK_PREFIXES) or device.startswith("/dev/"):
        target = device
    elif device.startswith("serial:"):
        target = device.removeprefix("serial:")
    else:
        raise AutopilotConfigError(f"unsupported autopilot device {device!r}")
    try:
        if target is device and device.lower().endswith(".tlog"):
            conn = mavutil.mavlogfile(device, robust_parsing=True)
        else:
            conn = mavutil.mavlink_connection(
                target, baud=baud, source_system=source_system,
                source_component=source_component, retries=1, reconnect_delay=0.1,
            )  # fmt: skip
    except (OSError, ValueError) as exc:
        raise AutopilotConnectionError(f"cannot open {device}: {exc}") from exc
    _speak_mavlink2(conn, source_system, source_component)
    conn.WIRE_PROTOCOL_VERSION = "2.0"
    conn.first_byte = False
    return conn


def connect(
    device: str, recording: Recording | None, baud: int, source_system: int,
    source_component: int,
) -> Any:
    """The replay link of ``recording`` if there is one, else ``open_link(device, ...)``."""
    if recording is not None:
        return ReplayLink(recording, source_system, source_component)
    return open_link(device, baud, source_system, source_component)


class ReplayLink:
    """The connection surface ``Autopilot`` uses, served from a recording."""

    fd = None
    mav: Any

    def __init__(self, recording: Recording, source_system: int, source_component: int) -> None:
        self.recording = recording
        _speak_mavlink2(self, source_system, source_component)

    def recv(self, n: int | None = None) -> bytes:
        frame = self.recording.take()
        return b"" if frame is None else frame.data

    def select(self, timeout: float) -> bool:
        return not self.recording.exhausted

    def write(self, buf: bytes) -> int:
        raise AutopilotReadOnlyError("a replayed autopilot link sends nothing")

    def close(self) -> None:
        return None

    def setup_signing(
        self, secret_key: bytes, sign_outgoing: bool = True, allow_unsigned_callback: Any = None,
        link_id: int = 0,
    ) -> None:
        signing = self.mav.signing
        signing.secret_key = secret_key
        signing.sign_outgoing = sign_outgoing
        signing.allow_unsigned_callback = allow_unsigned_callback
        signing.link_id = link_id
        signing.timestamp = 0
