"""``summarize(path)`` of a MAVLink telemetry log (.tlog) for ``field inspect``.

A .tlog is a sequence of ``uint64 big-endian µs timestamp`` + one MAVLink frame (the
format MAVProxy, QGroundControl and pymavlink write; ``Autopilot(tlog_path=...)``
writes it too). The file is replayed through ``drivers.autopilot.Autopilot`` so the
summary reports exactly what the driver would deliver and reject
(hardware-protocols.md 5.6).
"""

from __future__ import annotations

from pathlib import Path

from drivers.autopilot import Autopilot
from drivers.capture import CaptureSummary


def summarize(path: str | Path) -> CaptureSummary:
    """Counts per message type, decoded measurements, rejections and time span of a tlog."""
    summary = CaptureSummary(kind="tlog")
    with Autopilot(str(path), clock=None, target_system=None) as link:
        while (value := link.recv()) is not None:
            summary.stamp(value.stamp)
        health = link.health()
    summary.counts.update(health.received)
    summary.decoded.update(health.decoded)
    summary.rejected.update(health.rejected)
    summary.details = {
        "bad_data": health.bad_data,
        "seq_gaps": health.seq_gaps,
        "lost_messages": health.lost_messages,
        "heartbeats": health.heartbeats,
        "stamp_sources": health.stamp_sources,
    }
    return summary
