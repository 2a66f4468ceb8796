"""``summarize(path)``: a CAN capture of a Husky A300 run through the base driver.

Reads any log python-can's ``can.LogReader`` knows by suffix (candump ``.log``,
``.asc``, ``.blf``, ``.csv``, ``.trc``, ...; candump ``-L`` text under any other
suffix) and replays every frame into a real
``HuskyBase`` over a private in-process ``virtual`` bus, with the driver's clock
set to each frame's log timestamp. So the summary counts exactly what the driver
accepts, rejects (by reason, reference/hardware-protocols.md 2.3 and 9.2) and
delivers (WheelOdometry, health events such as silent controllers or power resets).

Known limit (python-can 4.6.1 ``CanutilsLogReader``): a candump error frame is
recognised only when its id has the bus-error class bit (0x80); its classes are
then lost. Other error ids read as data frames and count as ``unknown_id``.
"""

from __future__ import annotations

import re
import uuid
from collections import Counter
from pathlib import Path

import can
from can.io.generic import MessageReader

from drivers.capture import CaptureSummary
from drivers.husky_base import HuskyBase, HuskyBaseConfig
from drivers.husky_health import BaseHealth
from estimation.types import WheelOdometry

_CANDUMP_LINE = re.compile(r"^\(\d+(\.\d+)?\) \S+ [0-9A-Fa-f]+#")


class CaptureError(ValueError):
    """The file cannot be read as a CAN log."""


class _LogClock:
    """The driver's clock during replay: the timestamp of the frame being fed."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def summarize(path: str | Path, config: HuskyBaseConfig | None = None) -> CaptureSummary:
    """Counts per frame type, decoded measurements and rejected frames of a CAN log."""
    path = Path(path)
    if not path.is_file():
        raise CaptureError(f"no such capture file: {path}")
    try:
        reader = _open_reader(path)
    except (ValueError, OSError) as exc:
        raise CaptureError(f"cannot read {path} as a CAN log: {exc}") from exc
    summary = CaptureSummary(kind="can")
    events: Counter[str] = Counter()
    clock = _LogClock()
    channel = f"capture-{uuid.uuid4().hex}"
    cfg = config or HuskyBaseConfig(stream_hz=0.0)
    last_odometry: WheelOdometry | None = None
    feeder = can.Bus(interface="virtual", channel=channel)
    driver: HuskyBase | None = None
    try:
        for msg in _frames(reader, path):
            clock.t = msg.timestamp
            summary.stamp(msg.timestamp)
            if driver is None:  # started at the first frame, so ages use log time
                driver = HuskyBase(f"virtual:{channel}", clock, cfg)
            feeder.send(msg)
            while (value := driver.recv(0.0)) is not None:
                summary.decoded[type(value).__name__] += 1
                if isinstance(value, WheelOdometry):
                    last_odometry = value
                elif isinstance(value, BaseHealth) and value.reason != "periodic":
                    events[value.reason] += 1
        if driver is not None:
            _fill(summary, driver.health("end"), events, last_odometry)
    finally:
        if driver is not None:
            driver.close()
        feeder.shutdown()
    return summary


def _open_reader(path: Path) -> MessageReader:
    """python-can's reader for the suffix; candump ``-L`` text under any other suffix."""
    try:
        return can.LogReader(path)
    except ValueError:
        with path.open() as f:
            first = f.readline()
        if not _CANDUMP_LINE.match(first.strip()):
            raise
        return can.CanutilsLogReader(path)


def _frames(reader: MessageReader, path: Path) -> list[can.Message]:
    try:
        return list(reader)
    except (ValueError, IndexError, OSError) as exc:
        raise CaptureError(f"malformed CAN log {path}: {exc}") from exc
    finally:
        reader.stop()


def _fill(summary: CaptureSummary, health: BaseHealth, events: Counter[str],
          last: WheelOdometry | None) -> None:
    summary.counts.update(health.frames)
    data_rejects = sum(n for reason, n in health.rejected.items() if reason != "error_frame")
    if data_rejects:
        summary.counts["REJECTED"] += data_rejects
    summary.rejected.update(health.rejected)
    summary.details["health_events"] = dict(events)
    summary.details["error_classes"] = dict(health.error_classes)
    summary.details["bus_off_at_end"] = health.bus_off
    summary.details["joints"] = {
        j.name: {"can_id": j.can_id, "version": j.version, "power_resets": j.power_resets,
                 "silent_at_end": j.silent, "warning_flags": j.warning_flags,
                 "error_flags": j.error_flags}
        for j in health.joints
    }
    if last is not None:
        summary.details["travel_m"] = {"left": last.left_travel_m, "right": last.right_travel_m}
