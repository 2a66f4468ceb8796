"""An independent pcap writer for the tests (classic libpcap format, struct only).

Frames are Ethernet II / IPv4 / UDP (link type 1) or raw IPv4 (link type 101),
with a correct IPv4 header checksum and a zero (absent) UDP checksum.
"""

from __future__ import annotations

import struct
from pathlib import Path

LINKTYPE_ETHERNET = 1
LINKTYPE_RAW = 101


def _ipv4_checksum(header: bytes) -> int:
    total = sum(struct.unpack("!10H", header))
    while total >> 16:
        total = (total & 0xFFFF) + (total >> 16)
    return ~total & 0xFFFF


def udp_frame(payload: bytes, dport: int, sport: int = 2368, src: str = "192.168.1.201",
              dst: str = "192.168.1.100", link: int = LINKTYPE_ETHERNET) -> bytes:  # fmt: skip
    udp = struct.pack("!HHHH", sport, dport, 8 + len(payload), 0) + payload
    addrs = bytes(int(x) for x in src.split(".")) + bytes(int(x) for x in dst.split("."))
    header = struct.pack("!BBHHHBBH", 0x45, 0, 20 + len(udp), 0, 0x4000, 64, 17, 0) + addrs
    header = header[:10] + struct.pack("!H", _ipv4_checksum(header)) + header[12:]
    ip = header + udp
    if link == LINKTYPE_RAW:
        return ip
    return bytes.fromhex("ffffffffffff60765c0000010800") + ip


def arp_frame() -> bytes:
    return bytes.fromhex("ffffffffffff60765c0000010806") + bytes(28)


def write_pcap(path: Path, frames: list[tuple[float, bytes]], link: int) -> None:
    """Write ``(capture_time_s, frame)`` records, microsecond resolution."""
    with path.open("wb") as f:
        f.write(struct.pack("<IHHiIII", 0xA1B2C3D4, 2, 4, 0, 0, 65535, link))
        for t, frame in frames:
            sec, usec = divmod(round(t * 1e6), 1_000_000)
            f.write(struct.pack("<IIII", sec, usec, len(frame), len(frame)))
            f.write(frame)
