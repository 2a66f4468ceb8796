"""``summarize(path)``: a VLP-16 pcap run through the driver, for ``field inspect``.

Counts data / position datagrams, decoded scans and positions, rejections by
reason (hardware-protocols.md §6.4) and what the capture held that was not a
UDP datagram; the time span is that of the decoded stamps.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from drivers.capture import CaptureSummary
from drivers.velodyne.driver import VelodyneDriver
from drivers.velodyne.position import PositionPacket


def summarize(path: str | Path) -> CaptureSummary:
    """Replay ``path`` (pcap or pcapng) through ``VelodyneDriver`` and summarise it."""
    summary = CaptureSummary(kind="velodyne-vlp16")
    points: list[int] = []
    nmea_fixes = 0
    with VelodyneDriver(f"pcap:{Path(path)}") as driver:
        for message in driver:
            summary.stamp(message.stamp)
            if isinstance(message, PositionPacket):
                summary.decoded["PositionPacket"] += 1
                nmea_fixes += int(message.gprmc is not None and message.gprmc.valid)
            else:
                summary.decoded["LidarScan"] += 1
                points.append(len(message.points))
        health = driver.health()
        skipped = driver.capture_skipped()
    summary.counts.update(health.by_port)
    if skipped:
        summary.counts["not_udp"] = sum(skipped.values())
    summary.rejected.update(health.rejected)
    summary.rejected.update(skipped)
    summary.details = {
        "points_per_scan_mean": float(np.mean(points)) if points else 0.0,
        "gprmc_valid_fixes": nmea_fixes,
        "assembly": dict(health.assembly),
    }
    return summary
