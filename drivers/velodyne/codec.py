"""Vectorised decoding of VLP-16 data packets (hardware-protocols.md §6.1, §6.2, §8).

A 1206-byte packet holds 12 blocks of 32 channel slots plus a 6-byte footer.
``parse_packet`` validates one datagram cheaply (sizes, flags, azimuths, factory
bytes) and ``decode_packets`` turns a batch of validated packets into points with
numpy operations over whole packets, never a Python loop over points.

Frames: the sensor's own x/y are rotated into REP-103 (x forward, y left, z up),
so azimuth 0 looks along +x and azimuth 90° along -y (the head spins clockwise
seen from above). Rings are angle-sorted laser indices: ring 0 is -15°.
"""

from __future__ import annotations

import itertools
import struct
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from drivers.velodyne.errors import (
    BadAzimuthError,
    BadBlockFlagError,
    BadTimestampError,
    OversizeError,
    UnsupportedDeviceError,
    WrongSizeError,
)

PACKET_SIZE = 1206
BLOCKS_PER_PACKET = 12
SLOTS_PER_BLOCK = 32
LASERS = 16
POINTS_PER_PACKET = BLOCKS_PER_PACKET * SLOTS_PER_BLOCK
BLOCK_FLAG = 0xEEFF
AZIMUTH_UNITS = 36000
DISTANCE_UNIT_M = 0.002
PRODUCT_VLP16 = 0x22
US_PER_HOUR = 3_600_000_000

#: Firing timing of §6.2, in microseconds.
FIRING_PERIOD_US = 2.304
SEQUENCE_PERIOD_US = 55.296
BLOCK_PERIOD_US = 110.592
#: Single-return packet period (12 blocks); 753.5 packets/s, the "754" of §6.2.
PACKET_PERIOD_S = BLOCKS_PER_PACKET * BLOCK_PERIOD_US * 1e-6

#: Elevation of lasers 0..15 in degrees (§6.1, params/VLP16db.yaml).
VERTICAL_ANGLES_DEG = np.array(
    [-15, 1, -13, 3, -11, 5, -9, 7, -7, 9, -5, 11, -3, 13, -1, 15], dtype=np.float64
)
#: ``RING_OF_LASER[laser]`` is the laser's rank by elevation (ring 0 = lowest).
RING_OF_LASER = np.argsort(np.argsort(VERTICAL_ANGLES_DEG)).astype(np.uint16)


class ReturnMode(IntEnum):
    """Footer byte 1204 (§6.1)."""

    STRONGEST = 0x37
    LAST = 0x38
    DUAL = 0x39


_RETURN_DTYPE = np.dtype([("distance", "<u2"), ("reflectivity", "u1")])
_BLOCK_DTYPE = np.dtype(
    [("flag", "<u2"), ("azimuth", "<u2"), ("returns", _RETURN_DTYPE, (SLOTS_PER_BLOCK,))]
)
PACKET_DTYPE = np.dtype(
    [
        ("blocks", _BLOCK_DTYPE, (BLOCKS_PER_PACKET,)),
        ("timestamp", "<u4"),
        ("return_mode", "u1"),
        ("product_id", "u1"),
    ]
)
assert PACKET_DTYPE.itemsize == PACKET_SIZE
#: what ``parse_packet`` reads: each block's flag and azimuth, then the footer (one
#: ``unpack`` per packet: a numpy view per packet costs about 20 µs of GIL time at
#: 754 packets/s)
_HEADERS = struct.Struct("<" + "HH96x" * BLOCKS_PER_PACKET + "IBB")
assert _HEADERS.size == PACKET_SIZE

# Per slot (b, k) constants, in firing order b*32 + k.
_SLOT = np.arange(SLOTS_PER_BLOCK)
_CHANNEL = _SLOT % LASERS
_SEQUENCE = _SLOT // LASERS
_SLOT_RING = RING_OF_LASER[_CHANNEL]
_SLOT_ELEVATION = np.deg2rad(VERTICAL_ANGLES_DEG[_CHANNEL])
_BLOCK = np.arange(BLOCKS_PER_PACKET)[:, None]
#: Fraction of a block period elapsed at each slot's firing (azimuth interpolation, §6.2).
_SLOT_FRACTION = (_CHANNEL * FIRING_PERIOD_US + _SEQUENCE * SEQUENCE_PERIOD_US) / BLOCK_PERIOD_US


def _time_offsets_s(dual: bool) -> np.ndarray:
    """Point time after the packet timestamp, (12, 32) seconds (§6.2).

    Single return: ``(2b + seq)·55.296 + ch·2.304`` µs. In dual return the two
    blocks of a pair hold the same firings, so block ``b`` fires as block ``b//2``
    of the pair sequence (the upstream VLP-16 unpacker gets this wrong, §6.4).
    """
    firing_block = _BLOCK // 2 if dual else _BLOCK
    us = (2 * firing_block + _SEQUENCE) * SEQUENCE_PERIOD_US + _CHANNEL * FIRING_PERIOD_US
    return us * 1e-6


_TIME_OFFSETS = {False: _time_offsets_s(False).ravel(), True: _time_offsets_s(True).ravel()}
_SUPPORTED_MODES = frozenset(int(m) for m in ReturnMode)


@dataclass(frozen=True, slots=True)
class PacketInfo:
    """What a validated data packet says before its points are decoded."""

    timestamp_us: int
    return_mode: ReturnMode
    first_azimuth: int
    last_azimuth: int
    wraps: bool
    """True when a block azimuth within the packet is below its predecessor's."""


def parse_packet(data: bytes | bytearray | memoryview) -> PacketInfo:
    """Validate one data datagram; raise a ``PacketError`` subclass if it is malformed."""
    view = memoryview(data).cast("B")  # bytes, whatever the item size of a view
    n = view.nbytes
    if n < PACKET_SIZE:
        raise WrongSizeError(f"data packet of {n} bytes, expected {PACKET_SIZE}")
    if n > PACKET_SIZE:
        raise OversizeError(f"data packet of {n} bytes, expected {PACKET_SIZE}")
    fields = _HEADERS.unpack(view)
    flags, azimuth = fields[0:-3:2], fields[1:-3:2]
    for block, flag in enumerate(flags):
        if flag != BLOCK_FLAG:
            raise BadBlockFlagError(f"block {block} flag 0x{flag:04X}, expected 0xEEFF")
    if max(azimuth) >= AZIMUTH_UNITS:
        raise BadAzimuthError(f"block azimuth {max(azimuth)} outside 0..35999")
    timestamp_us, mode, product = fields[-3:]
    if mode not in _SUPPORTED_MODES or product != PRODUCT_VLP16:
        raise UnsupportedDeviceError(
            f"return mode 0x{mode:02X} / product 0x{product:02X} is not a VLP-16 packet"
        )
    if timestamp_us >= US_PER_HOUR:
        raise BadTimestampError(f"timestamp {timestamp_us} µs is past the hour")
    return PacketInfo(
        timestamp_us=timestamp_us,
        return_mode=ReturnMode(mode),
        first_azimuth=azimuth[0],
        last_azimuth=azimuth[-1],
        wraps=any(b - a < -AZIMUTH_UNITS // 2 for a, b in itertools.pairwise(azimuth)),
    )


@dataclass(frozen=True, slots=True, eq=False)
class DecodedPoints:
    """Every slot of a batch of packets, in firing order (``N * 384`` entries each).

    ``valid`` is False where the distance is 0 (no return). ``time`` is absolute
    (packet stamp plus firing offset), ``azimuth`` in 0.01° after interpolation.
    """

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    intensity: np.ndarray
    ring: np.ndarray
    time: np.ndarray
    azimuth: np.ndarray
    valid: np.ndarray

    def __len__(self) -> int:
        return len(self.time)

    def slice(self, start: int, stop: int | None = None) -> DecodedPoints:
        """The entries ``start:stop`` as a new ``DecodedPoints``."""
        s = np.s_[start:stop]
        return DecodedPoints(
            self.x[s], self.y[s], self.z[s], self.intensity[s], self.ring[s],
            self.time[s], self.azimuth[s], self.valid[s],
        )  # fmt: skip

    @staticmethod
    def concatenate(parts: list[DecodedPoints]) -> DecodedPoints:
        names = DecodedPoints.__slots__
        return DecodedPoints(*(np.concatenate([getattr(p, n) for p in parts]) for n in names))


def as_packet_records(packets: bytes | bytearray | np.ndarray) -> np.ndarray:
    """View concatenated 1206-byte packets (bytes or an (N, 1206) uint8 array) as records."""
    buffer = packets if isinstance(packets, bytes | bytearray) else np.ascontiguousarray(packets)
    return np.frombuffer(buffer, dtype=PACKET_DTYPE)


def _block_deltas(azimuth: np.ndarray, dual: bool) -> np.ndarray:
    """Azimuth advance per block period for each block, (N, 12) in 0.01° (§6.2, §6.4).

    The advance is taken to the next firing group within the packet (the next
    block, or the next block pair in dual mode); the last group reuses the
    previous advance, as the upstream driver does.
    """
    step = 2 if dual else 1
    groups = azimuth[:, ::step]
    delta = np.mod(np.diff(groups, axis=1), AZIMUTH_UNITS)
    delta = np.concatenate([delta, delta[:, -1:]], axis=1)
    return np.repeat(delta, step, axis=1)


def decode_packets(
    packets: bytes | bytearray | np.ndarray, stamps: np.ndarray | list[float]
) -> DecodedPoints:
    """Decode validated packets into points; ``stamps[i]`` is packet i's first-firing time.

    All packets of a batch must share one return mode (a sensor's mode is fixed;
    the assembler starts a new batch when it changes).
    """
    records = as_packet_records(packets)
    n = len(records)
    stamps = np.asarray(stamps, dtype=np.float64)
    if stamps.shape != (n,):
        raise ValueError(f"need one stamp per packet: {n} packets, stamps {stamps.shape}")
    blocks = records["blocks"]
    dual = n > 0 and int(records["return_mode"][0]) == ReturnMode.DUAL
    block_az = blocks["azimuth"].astype(np.float64)
    delta = _block_deltas(block_az, dual)
    azimuth = block_az[:, :, None] + delta[:, :, None] * _SLOT_FRACTION
    azimuth = np.mod(azimuth, AZIMUTH_UNITS).reshape(n, POINTS_PER_PACKET)

    returns = blocks["returns"]
    distance = returns["distance"].reshape(n, POINTS_PER_PACKET) * DISTANCE_UNIT_M
    alpha = np.deg2rad(azimuth * 0.01)
    horizontal = distance.reshape(n, BLOCKS_PER_PACKET, SLOTS_PER_BLOCK) * np.cos(_SLOT_ELEVATION)
    horizontal = horizontal.reshape(n, POINTS_PER_PACKET)
    elevation_sin = np.tile(np.sin(_SLOT_ELEVATION), BLOCKS_PER_PACKET)
    time = stamps[:, None] + _TIME_OFFSETS[dual]
    return DecodedPoints(
        x=(horizontal * np.cos(alpha)).ravel(),
        y=(-horizontal * np.sin(alpha)).ravel(),
        z=(distance * elevation_sin).ravel(),
        intensity=returns["reflectivity"].reshape(-1).astype(np.float32),
        ring=np.tile(_SLOT_RING, n * BLOCKS_PER_PACKET),
        time=time.ravel(),
        azimuth=azimuth.ravel(),
        valid=(distance > 0).ravel(),
    )
