"""Reading UDP datagrams out of pcap / pcapng captures of a VLP-16 (with dpkt).

Captures made with tcpdump or Wireshark on the robot's lidar interface hold
Ethernet (or Linux cooked, or raw IP) frames; this module yields the UDP
payloads with their capture time, source address and destination port, and
says why it skipped anything else (non-UDP frames, IP fragments).
"""

from __future__ import annotations

import socket
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import dpkt

from drivers.velodyne.errors import VelodyneInitError

_PCAPNG_MAGIC = b"\x0a\x0d\x0d\x0a"
_DLT_NULL, _DLT_EN10MB, _DLT_RAW, _DLT_LINUX_SLL, _DLT_IPV4 = 0, 1, 101, 113, 228


@dataclass(frozen=True, slots=True)
class CapturedDatagram:
    """One UDP datagram from a capture; ``time`` is the capture timestamp (s)."""

    time: float
    source: str
    port: int
    payload: bytes


def _network_layer(link_type: int, frame: bytes) -> Any:
    """The IP packet inside a link-layer frame, or ``None`` if it is not IP."""
    if link_type == _DLT_EN10MB:
        layer = dpkt.ethernet.Ethernet(frame).data
    elif link_type == _DLT_LINUX_SLL:
        layer = dpkt.sll.SLL(frame).data
    elif link_type == _DLT_NULL:
        layer = dpkt.loopback.Loopback(frame).data
    else:
        version = frame[0] >> 4 if frame else 0
        layer = dpkt.ip.IP(frame) if version == 4 else dpkt.ip6.IP6(frame)
    return layer if isinstance(layer, dpkt.ip.IP | dpkt.ip6.IP6) else None


def _source_address(ip: Any) -> str:
    family = socket.AF_INET if isinstance(ip, dpkt.ip.IP) else socket.AF_INET6
    return socket.inet_ntop(family, ip.src)


class PcapReader:
    """Iterate over a capture's UDP datagrams; ``skipped`` counts what was not one."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.skipped: Counter[str] = Counter()
        try:
            self._file: BinaryIO = self.path.open("rb")
        except OSError as exc:
            raise VelodyneInitError(f"cannot open capture {self.path}: {exc}") from exc
        try:
            magic = self._file.read(4)
            self._file.seek(0)
            reader_class = dpkt.pcapng.Reader if magic == _PCAPNG_MAGIC else dpkt.pcap.Reader
            self._reader = reader_class(self._file)
        except (ValueError, dpkt.Error) as exc:
            self._file.close()
            raise VelodyneInitError(f"{self.path} is not a pcap/pcapng capture: {exc}") from exc
        self._link_type = int(self._reader.datalink())
        if self._link_type not in (_DLT_NULL, _DLT_EN10MB, _DLT_RAW, _DLT_LINUX_SLL, _DLT_IPV4):
            self._file.close()
            raise VelodyneInitError(f"{self.path}: unsupported link type {self._link_type}")

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> PcapReader:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __iter__(self) -> Iterator[CapturedDatagram]:
        try:
            for time, frame in self._reader:
                datagram = self._datagram(float(time), bytes(frame))
                if datagram is not None:
                    yield datagram
        except (dpkt.NeedData, dpkt.UnpackError):
            self.skipped["truncated_capture"] += 1

    def _datagram(self, time: float, frame: bytes) -> CapturedDatagram | None:
        try:
            ip = _network_layer(self._link_type, frame)
        except (dpkt.UnpackError, dpkt.NeedData, IndexError):
            self.skipped["bad_frame"] += 1
            return None
        if ip is None:
            self.skipped["not_ip"] += 1
            return None
        if isinstance(ip, dpkt.ip.IP) and (ip.offset != 0 or ip.mf):
            self.skipped["ip_fragment"] += 1
            return None
        udp = ip.data
        if not isinstance(udp, dpkt.udp.UDP):
            self.skipped["not_udp"] += 1
            return None
        payload = bytes(udp.data)[: max(udp.ulen - 8, 0)]
        return CapturedDatagram(time, _source_address(ip), int(udp.dport), payload)
