"""Hand-built VLP-16 packets for the tests, written with ``struct`` from the layout of
hardware-protocols.md §6.1 (independent of ``drivers.velodyne.codec``)."""

from __future__ import annotations

import struct
from collections.abc import Sequence

LASER_ELEVATION_DEG = [-15, 1, -13, 3, -11, 5, -9, 7, -7, 9, -5, 11, -3, 13, -1, 15]


def golden_packet(
    azimuths: Sequence[int],
    distances: Sequence[Sequence[int]],
    reflectivity: Sequence[Sequence[int]] | None = None,
    timestamp_us: int = 0,
    return_mode: int = 0x37,
    product: int = 0x22,
    flag: int = 0xEEFF,
) -> bytes:
    """12 blocks: ``azimuths[b]`` (0.01°), ``distances[b][k]`` (2 mm units) per slot k."""
    out = bytearray()
    for b in range(12):
        out += struct.pack("<HH", flag, azimuths[b])
        for k in range(32):
            refl = reflectivity[b][k] if reflectivity is not None else 7
            out += struct.pack("<HB", distances[b][k], refl)
    out += struct.pack("<IBB", timestamp_us, return_mode, product)
    assert len(out) == 1206
    return bytes(out)


def uniform_packet(first_azimuth: int, step: int, distance: int, timestamp_us: int) -> bytes:
    """Blocks ``step`` apart (mod 36000), every slot at ``distance``."""
    azimuths = [(first_azimuth + step * b) % 36000 for b in range(12)]
    return golden_packet(azimuths, [[distance] * 32] * 12, timestamp_us=timestamp_us)


def revolution_stream(n_packets: int, step: int = 40, first_azimuth: int = 18000,
                      distance: int = 2500, t0_us: int = 100_000_000) -> list[bytes]:  # fmt: skip
    """Consecutive packets of a head turning ``step`` per block, 1327.104 µs apart."""
    return [
        uniform_packet(first_azimuth + 12 * step * i, step, distance, t0_us + round(i * 1327.104))
        for i in range(n_packets)
    ]
