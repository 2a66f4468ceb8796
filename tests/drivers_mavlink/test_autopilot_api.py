"""Driver surface: typed errors, serial devices (a pty pair), replay read-only."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest
from test_autopilot_malformed import Sender

from drivers.autopilot import (
    Autopilot,
    AutopilotClosedError,
    AutopilotConfigError,
    AutopilotConnectionError,
    AutopilotError,
    AutopilotReadOnlyError,
    AutopilotTimeoutError,
    SigningConfig,
)
from estimation.types import GpsFix


def test_configuration_errors_are_typed(tmp_path: Path) -> None:
    with pytest.raises(AutopilotConfigError):
        Autopilot("carrier-pigeon:1", time.monotonic)
    with pytest.raises(AutopilotConfigError):
        Autopilot("udpin:127.0.0.1:0", None)
    with pytest.raises(AutopilotConnectionError):
        Autopilot(str(tmp_path / "missing.tlog"), None)
    with pytest.raises(AutopilotConfigError):
        SigningConfig(b"short")
    assert issubclass(AutopilotConfigError, AutopilotError)


def test_closed_timeout_and_read_only(tmp_path: Path) -> None:
    link = Autopilot("udpin:127.0.0.1:0", time.monotonic)
    with pytest.raises(AutopilotTimeoutError):
        link.wait_heartbeat(timeout=0.05)
    assert link.recv(timeout=0.05) is None
    link.close()
    link.close()
    with pytest.raises(AutopilotClosedError):
        link.recv(timeout=0.0)
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    with Autopilot(str(empty), None) as replay:
        assert replay.recv() is None and replay.at_end
        with pytest.raises(AutopilotReadOnlyError):
            replay.request_message_rates({"GPS_RAW_INT": 5.0})


def test_serial_device_through_a_pty() -> None:
    master, slave = os.openpty()
    try:
        with Autopilot(os.ttyname(slave), time.monotonic, baud=57600) as link:
            sender = Sender(0)
            os.write(master, sender.heartbeat() + sender.gps())
            fix = link.recv(timeout=2.0)
            assert isinstance(fix, GpsFix) and fix.latitude_deg == 47.3977
            assert link.health().heartbeats == 1
    finally:
        os.close(master)
        os.close(slave)
