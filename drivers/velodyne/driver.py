"""The VLP-16 driver: UDP (or pcap replay) datagrams in, ``LidarScan`` and positions out.

Shaped like a python-can bus: ``recv(timeout)`` blocks for the next message,
``close`` (or a ``with`` block) releases the sockets, errors are typed
(``drivers.velodyne.errors``). Configured by one URL-like string:

- ``udp://0.0.0.0:2368?position_port=8308`` on the robot;
- ``udp://127.0.0.1:PORT`` against the emulator (port 0 binds a free port,
  see ``data_address``);
- ``pcap:/path/file.pcap`` to replay a capture (``data_port``/``position_port``
  select the datagrams, defaults 2368/8308);
- ``replay:`` with ``VelodyneDriver.from_recording(frames)`` to replay what a
  ``raw_sink`` recorded (``drivers.raw``).

Other query keys: ``device_ip`` (skip datagrams from other sources, §6.4),
``stamp=packet|host`` (see ``stamps``), ``frame_id``.

Malformed input (hardware-protocols.md §6.4) is counted in ``health().rejected``
by reason and skipped, never delivered. Unlike upstream, oversize datagrams are
detected (the receive buffer is larger than a packet) and rejected.

Raw tap (``drivers.raw``): ``raw_sink(channel, stamp, payload)`` gets every datagram
before it is decoded, with the clock reading the driver then uses as its receive time;
channels ``data`` and ``position``, with ``/foreign`` appended for a datagram whose
source is not ``device_ip``. A replay reproduces scans, positions and counters exactly.
``recv(timeout)`` ends on the injected clock or after ``timeout`` of idle socket waits.
"""

from __future__ import annotations

import select
import socket
from collections import Counter, deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field, replace
from urllib.parse import parse_qsl, urlsplit

from drivers.raw import (
    FOREIGN_SUFFIX,
    VELODYNE_DATA_CHANNEL,
    VELODYNE_POSITION_CHANNEL,
    RawSink,
    Recording,
    RecvBudget,
)
from drivers.velodyne.assembler import ScanAssembler
from drivers.velodyne.codec import PACKET_PERIOD_S, parse_packet
from drivers.velodyne.errors import (
    PacketError,
    VelodyneClosedError,
    VelodyneError,
    VelodyneInitError,
)
from drivers.velodyne.pcap import CapturedDatagram, PcapReader
from drivers.velodyne.position import PositionPacket, parse_position_packet
from drivers.velodyne.stamps import StampPolicy, resolve_hour
from estimation.types import LidarScan

DATA_PORT = 2368
POSITION_PORT = 8308
_RECV_BUFFER = 65536
_SOCKET_RCVBUF = 4 * 1024 * 1024
_QUERY_KEYS = {"position_port", "data_port", "device_ip", "stamp", "frame_id"}
_CHANNEL_ROLES = {VELODYNE_DATA_CHANNEL: DATA_PORT, VELODYNE_POSITION_CHANNEL: POSITION_PORT}
_ROLE_CHANNELS = {role: channel for channel, role in _CHANNEL_ROLES.items()}

Message = LidarScan | PositionPacket


@dataclass
class VelodyneHealth:
    """Counters of a driver since it opened (a snapshot: ``health()`` copies them)."""

    datagrams: int = 0
    by_port: Counter[str] = field(default_factory=Counter)
    """Datagrams per role: ``data``, ``position``, ``other`` (pcap: any other UDP port)."""
    packets: int = 0
    position_packets: int = 0
    scans: int = 0
    rejected: Counter[str] = field(default_factory=Counter)
    assembly: Counter[str] = field(default_factory=Counter)


@dataclass(frozen=True)
class DriverConfig:
    """A parsed driver URL."""

    scheme: str
    host: str
    data_port: int
    position_port: int | None
    path: str
    device_ip: str | None
    stamp: StampPolicy
    frame_id: str

    @staticmethod
    def parse(url: str) -> DriverConfig:
        parts = urlsplit(url)
        query = dict(parse_qsl(parts.query, strict_parsing=False))
        unknown = set(query) - _QUERY_KEYS
        if unknown:
            raise VelodyneInitError(f"unknown driver URL keys {sorted(unknown)} in {url!r}")
        try:
            stamp = StampPolicy(query.get("stamp", "packet"))
            if parts.scheme == "udp":
                if parts.hostname is None or parts.port is None:
                    raise ValueError("udp URL needs host:port")
                host, data_port = parts.hostname, parts.port
                position = query.get("position_port")
                position_port = int(position) if position is not None else None
            elif parts.scheme == "pcap":
                if not parts.path:
                    raise ValueError("pcap URL needs a file path")
                host, data_port = "", int(query.get("data_port", DATA_PORT))
                position_port = int(query.get("position_port", POSITION_PORT))
            elif parts.scheme == "replay":
                host, data_port, position_port = "", DATA_PORT, POSITION_PORT
            else:
                raise ValueError(f"scheme {parts.scheme!r} is not udp, pcap or replay")
        except ValueError as exc:
            raise VelodyneInitError(f"bad Velodyne driver URL {url!r}: {exc}") from exc
        return DriverConfig(
            parts.scheme, host, data_port, position_port, parts.path,
            query.get("device_ip"), stamp, query.get("frame_id", "velodyne"),
        )  # fmt: skip


def _channels() -> list[str]:
    return [c + suffix for c in _CHANNEL_ROLES for suffix in ("", FOREIGN_SUFFIX)]


def _no_clock() -> float:
    raise VelodyneError("this driver was opened without a clock")


def _bind(host: str, port: int) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, _SOCKET_RCVBUF)
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise VelodyneInitError(f"cannot bind UDP {host}:{port}: {exc}") from exc
    sock.setblocking(False)
    return sock


class VelodyneDriver:
    """A VLP-16 on UDP or in a capture. ``clock`` (required for UDP) gives stack time.

    ``recv`` returns the next ``LidarScan`` (one full revolution, §6.2) or
    ``PositionPacket``, or ``None`` when ``timeout`` seconds of the injected clock
    pass without one (``None`` blocks indefinitely). A pcap replay ignores
    ``timeout`` and returns ``None`` once the capture is exhausted (``at_end``);
    it resolves stamps against each datagram's capture time instead of ``clock``.
    """

    def __init__(
        self, url: str, clock: Callable[[], float] | None = None, *,
        raw_sink: RawSink | None = None,
        recording: Iterable[tuple[str, float, bytes]] | None = None,
    ) -> None:
        self.config = DriverConfig.parse(url)
        if self.config.scheme == "udp" and clock is None:
            raise VelodyneInitError("a UDP Velodyne driver needs an injected clock")
        if (self.config.scheme == "replay") != (recording is not None):
            raise VelodyneInitError("a 'replay:' URL goes with recording=frames")
        self._recording = None if recording is None else Recording(recording, _channels())
        if self._recording is not None:
            clock = self._recording.clock
        self._clock: Callable[[], float] = clock if clock is not None else _no_clock
        self._raw_sink = raw_sink
        self._health = VelodyneHealth()
        self._assembler = ScanAssembler(frame_id=self.config.frame_id)
        self._pending: deque[Message] = deque()
        self._buffer = bytearray(_RECV_BUFFER)
        self._sockets: dict[socket.socket, int] = {}
        self._capture: Iterator[CapturedDatagram] | None = None
        self._reader: PcapReader | None = None
        self._closed = False
        self.at_end = False
        self._capture_roles = {self.config.data_port: DATA_PORT}
        if self.config.position_port is not None:
            self._capture_roles[self.config.position_port] = POSITION_PORT
        if self.config.scheme == "pcap":
            self._reader = PcapReader(self.config.path)
            self._capture = iter(self._reader)
        elif self._recording is None:
            self._open_sockets()

    @classmethod
    def from_recording(
        cls, frames: Iterable[tuple[str, float, bytes]], url: str = "replay:",
        *, raw_sink: RawSink | None = None,
    ) -> VelodyneDriver:
        """Replay ``(channel, stamp, payload)`` datagrams a ``raw_sink`` recorded; ``url``
        (``replay:?stamp=...&frame_id=...``) must carry the live driver's options."""
        return cls(url, raw_sink=raw_sink, recording=frames)

    def _open_sockets(self) -> None:
        cfg = self.config
        data = _bind(cfg.host, cfg.data_port)
        self._sockets[data] = DATA_PORT
        if cfg.position_port is not None:
            try:
                self._sockets[_bind(cfg.host, cfg.position_port)] = POSITION_PORT
            except VelodyneInitError:
                data.close()
                raise

    @property
    def data_address(self) -> tuple[str, int]:
        """The bound (host, port) of the data socket (UDP only)."""
        return self._bound(DATA_PORT)

    @property
    def position_address(self) -> tuple[str, int]:
        """The bound (host, port) of the position socket (UDP with ``position_port``)."""
        return self._bound(POSITION_PORT)

    def _bound(self, role: int) -> tuple[str, int]:
        for sock, sock_role in self._sockets.items():
            if sock_role == role:
                host, port = sock.getsockname()[:2]
                return str(host), int(port)
        raise VelodyneInitError("this driver has no such socket")

    def capture_skipped(self) -> Counter[str]:
        """Frames of a pcap that held no UDP datagram, by reason (empty for UDP)."""
        return Counter(self._reader.skipped) if self._reader is not None else Counter()

    def health(self) -> VelodyneHealth:
        """A copy of the counters (packets, scans, rejected by reason, assembly events)."""
        h = self._health
        return VelodyneHealth(
            h.datagrams, Counter(h.by_port), h.packets, h.position_packets, h.scans,
            Counter(h.rejected), Counter(self._assembler.counts),
        )  # fmt: skip

    def recv(self, timeout: float | None = None) -> Message | None:
        """The next scan or position packet, or ``None`` on timeout / end of capture."""
        if self._closed:
            raise VelodyneClosedError("recv on a closed Velodyne driver")
        if self._capture is not None:
            return self._recv_capture()
        if self._recording is not None:
            return self._recv_recording()
        budget = RecvBudget(self._clock, timeout)
        while not self._pending:
            if budget.expired():
                return None
            wait = budget.wait()
            if not self._receive_ready(wait):
                budget.idle(wait)
        return self._pending.popleft()

    def _recv_recording(self) -> Message | None:
        assert self._recording is not None
        while not self._pending:
            frame = self._recording.take()
            if frame is None:
                self.at_end = True
                return None
            channel, foreign = frame.channel.removesuffix(FOREIGN_SUFFIX), frame.channel
            self._deliver(_CHANNEL_ROLES[channel], frame.data, foreign != channel, frame.stamp)
        return self._pending.popleft()

    def _recv_capture(self) -> Message | None:
        assert self._capture is not None
        while not self._pending:
            datagram = next(self._capture, None)
            if datagram is None:
                self.at_end = True
                return None
            role = self._capture_roles.get(datagram.port)
            if role is None:
                self._health.datagrams += 1
                self._health.by_port["other"] += 1
                continue
            self._deliver(role, datagram.payload, self._foreign(datagram.source), datagram.time)
        return self._pending.popleft()

    def _receive_ready(self, wait: float) -> bool:
        """Drain whatever datagrams are waiting, after waiting up to ``wait`` s for one;
        False if none came."""
        ready, _, _ = select.select(list(self._sockets), [], [], wait)
        for sock in ready:
            while True:
                try:
                    size, address = sock.recvfrom_into(self._buffer)
                except BlockingIOError:
                    break
                payload = bytes(memoryview(self._buffer)[:size])
                role, foreign, stamp = self._sockets[sock], self._foreign(address[0]), self._clock()
                if self._raw_sink is not None:
                    channel = _ROLE_CHANNELS[role] + (FOREIGN_SUFFIX if foreign else "")
                    self._raw_sink(channel, stamp, payload)
                self._deliver(role, payload, foreign, stamp)
        return bool(ready)

    def _foreign(self, source: str) -> bool:
        return self.config.device_ip is not None and source != self.config.device_ip

    def _stamp(self, timestamp_us: int, reference: float, duration: float) -> float:
        if self.config.stamp is StampPolicy.HOST:
            return reference - duration
        return resolve_hour(timestamp_us, reference)

    def _deliver(self, role: int, payload: bytes, foreign: bool, reference: float) -> None:
        """Decode one datagram; queue what it completes; count and skip what is malformed."""
        self._health.datagrams += 1
        self._health.by_port["position" if role == POSITION_PORT else "data"] += 1
        if foreign:
            self._health.rejected["wrong_source"] += 1
            return
        try:
            if role == POSITION_PORT:
                position = parse_position_packet(payload, reference)
                stamp = self._stamp(position.timestamp_us, reference, 0.0)
                self._pending.append(replace(position, stamp=stamp))
                self._health.position_packets += 1
                return
            info = parse_packet(payload)
        except PacketError as exc:
            self._health.rejected[exc.reason] += 1
            return
        self._health.packets += 1
        stamp = self._stamp(info.timestamp_us, reference, PACKET_PERIOD_S)
        for scan in self._assembler.add(payload, info, stamp):
            self._health.scans += 1
            self._pending.append(scan)

    def __iter__(self) -> Iterator[Message]:
        """Messages until the capture ends (forever on UDP)."""
        while (message := self.recv()) is not None:
            yield message

    def close(self) -> None:
        """Release sockets / the capture file; further ``recv`` raises ``VelodyneClosedError``."""
        if self._closed:
            return
        self._closed = True
        for sock in self._sockets:
            sock.close()
        self._sockets.clear()
        if self._reader is not None:
            self._reader.close()

    def __enter__(self) -> VelodyneDriver:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
