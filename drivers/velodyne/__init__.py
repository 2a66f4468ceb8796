"""Velodyne VLP-16 lidar driver (hardware-protocols.md §6, §8).

``VelodyneDriver(url, clock)`` receives data and position packets over UDP or
from a pcap capture and delivers ``estimation.types.LidarScan`` revolutions and
``PositionPacket`` values; ``summarize(path)`` summarises a capture for
``field inspect``.
"""

from drivers.velodyne.capture import summarize
from drivers.velodyne.driver import VelodyneDriver, VelodyneHealth
from drivers.velodyne.errors import (
    PacketError,
    VelodyneClosedError,
    VelodyneError,
    VelodyneInitError,
)
from drivers.velodyne.position import Gprmc, PositionPacket, PpsStatus

__all__ = [
    "Gprmc",
    "PacketError",
    "PositionPacket",
    "PpsStatus",
    "VelodyneClosedError",
    "VelodyneDriver",
    "VelodyneError",
    "VelodyneHealth",
    "VelodyneInitError",
    "summarize",
]
