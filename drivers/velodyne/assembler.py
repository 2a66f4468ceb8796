"""Scan assembly: cut the VLP-16 packet stream into revolutions at the azimuth wrap.

hardware-protocols.md §6.2 and §8. Packets are buffered raw and decoded in one
vectorised batch when a block azimuth wraps past 0°; the batch is then cut at
the first point whose interpolated azimuth is below its predecessor's, so a
scan holds exactly one revolution starting at azimuth 0 (the cut angle). The
points after the cut start the next scan.

The stream before the first wrap is a partial revolution: it is dropped, as
are buffers interrupted by a time gap, a time reversal or a return-mode change
(each counted in ``counts``). Points without a return (distance 0) are dropped.
"""

from __future__ import annotations

from collections import Counter
from itertools import pairwise

import numpy as np

from drivers.velodyne.codec import AZIMUTH_UNITS, DecodedPoints, PacketInfo, decode_packets
from estimation.types import LIDAR_POINT_DTYPE, LidarScan

#: An azimuth drop larger than half a turn between consecutive firings is a wrap.
_WRAP_THRESHOLD = -AZIMUTH_UNITS // 2


def to_lidar_scan(points: DecodedPoints, frame_id: str) -> LidarScan:
    """The returns of ``points`` as a ``LidarScan`` stamped at its first return."""
    keep = points.valid
    out = np.empty(int(np.count_nonzero(keep)), dtype=LIDAR_POINT_DTYPE)
    time = points.time[keep]
    stamp = float(time[0]) if len(time) else float(points.time[0])
    out["x"] = points.x[keep]
    out["y"] = points.y[keep]
    out["z"] = points.z[keep]
    out["intensity"] = points.intensity[keep]
    out["ring"] = points.ring[keep]
    out["time"] = time - stamp
    return LidarScan(stamp=stamp, points=out, frame_id=frame_id)


class ScanAssembler:
    """Feed validated packets with ``add``; it returns the scans they complete.

    ``max_packets`` bounds a revolution (151 packets at the slowest 300 rpm) so a
    stalled motor cannot grow the buffer without limit; ``max_gap_s`` is the
    largest stamp gap between consecutive packets within one scan.
    """

    def __init__(
        self, frame_id: str = "velodyne", max_packets: int = 400, max_gap_s: float = 0.25
    ) -> None:
        self.frame_id = frame_id
        self.max_packets = max_packets
        self.max_gap_s = max_gap_s
        self.counts: Counter[str] = Counter()
        self._raw: list[bytes] = []
        self._stamps: list[float] = []
        self._carry: DecodedPoints | None = None
        self._synced = False
        self._mode: int | None = None
        self._last_azimuth: int | None = None
        self._last_stamp: float | None = None

    def reset(self, reason: str | None = None) -> None:
        """Forget the revolution in progress (counted under ``reason`` if one is given)."""
        if reason is not None and (self._raw or self._carry is not None):
            self.counts[reason] += 1
        self._raw, self._stamps, self._carry = [], [], None
        self._synced = False
        self._last_azimuth = None

    def add(self, data: bytes, info: PacketInfo, stamp: float) -> list[LidarScan]:
        """Add one packet (already checked by ``parse_packet``) stamped at its first firing."""
        if self._mode is not None and info.return_mode != self._mode:
            self.reset("return_mode_change")
        elif self._last_stamp is not None and not (
            0.0 <= stamp - self._last_stamp <= self.max_gap_s
        ):
            self.reset("time_discontinuity")
        self._mode = int(info.return_mode)
        self._last_stamp = stamp
        wrapped = info.wraps or (
            self._last_azimuth is not None
            and info.first_azimuth - self._last_azimuth < _WRAP_THRESHOLD
        )
        self._last_azimuth = info.last_azimuth
        self._raw.append(bytes(data))
        self._stamps.append(stamp)
        if wrapped:
            return self._cut()
        if len(self._raw) > self.max_packets:
            self.reset("overlong_revolution")
        return []

    def _cut(self) -> list[LidarScan]:
        decoded = decode_packets(b"".join(self._raw), self._stamps)
        if self._carry is not None:
            decoded = DecodedPoints.concatenate([self._carry, decoded])
        self._raw, self._stamps = [], []
        cuts = np.flatnonzero(np.diff(decoded.azimuth) < _WRAP_THRESHOLD) + 1
        if len(cuts) == 0:  # the wrap was a block-level artefact; keep accumulating
            self._carry = decoded
            return []
        bounds = [0, *cuts.tolist()]
        scans = []
        for start, stop in pairwise(bounds):
            if self._synced:
                scans.append(to_lidar_scan(decoded.slice(start, stop), self.frame_id))
            else:
                self.counts["partial_revolution"] += 1
                self._synced = True
        self._carry = decoded.slice(bounds[-1])
        return scans
