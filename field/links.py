"""Links between robots over Zenoh (DESIGN.md section 6).

Keys: ``fleet/<robot>/alive`` (liveliness token, one per robot),
``fleet/<from>/ddf/<to>`` (fusion messages and acknowledgements from ``from``).

A ``ZenohLink`` moves frames of :mod:`estimation.fusion.wire` for one neighbour and
checks, on receipt, everything that does not need the estimator: the frame parses,
it comes from the neighbour and is addressed to us, and it is not a replay — within
an epoch, message sequence numbers must increase; a frame from an older epoch is
stale; a newer epoch means the neighbour restarted (reported as an event, so the
node can reset that link's channel filter). Rejected frames are counted by reason
and never delivered. Frames are taken by the link's own thread, ``zrx-<peer>``
(drivers/zenoh_receiver.py, favoured with Zenoh's threads by ``runtime.zenoh_realtime``),
which only decodes and enqueues: no estimator work, no Zenoh calls there.

Content checks (dimensions, finite values, PSD, the link's variables) belong to the
receiver's fusion step: :meth:`estimation.fusion.messages.FusionMessage.validate`.
"""

from __future__ import annotations

import threading
from collections import Counter
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Protocol

import zenoh

from drivers.zenoh_receiver import SubscriberThread
from estimation.fusion.messages import FusionMessage
from estimation.fusion.wire import Ack, WireFormatError, decode, encode


def alive_key(robot: str) -> str:
    return f"fleet/{robot}/alive"


def ddf_key(sender: str, recipient: str) -> str:
    return f"fleet/{sender}/ddf/{recipient}"


class LinkEventKind(StrEnum):
    MESSAGE = "message"
    ACK = "ack"
    PEER_ALIVE = "peer_alive"
    PEER_LOST = "peer_lost"
    PEER_RESTARTED = "peer_restarted"


@dataclass(frozen=True)
class LinkEvent:
    peer: str
    kind: LinkEventKind
    frame: FusionMessage | Ack | None = None


class EventSink(Protocol):
    """Where a link puts its events (the node's queue); must not block."""

    def put(self, event: LinkEvent) -> None: ...


class ZenohLink:
    """One neighbour's fusion traffic: publish ours, validate and enqueue theirs."""

    def __init__(
        self,
        session: zenoh.Session,
        me: str,
        peer: str,
        epoch: int,
        events: EventSink,
    ) -> None:
        self.me, self.peer, self.epoch = me, peer, epoch
        self._events = events
        self._lock = threading.Lock()
        self._next_seq = 0
        self.peer_epoch: int | None = None
        self._last_seq: int | None = None
        self.peer_alive = False
        self.bytes_sent = 0
        self.bytes_received = 0
        self.sent: Counter[str] = Counter()
        self.received: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self._publisher = session.declare_publisher(
            ddf_key(me, peer), congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._receiver = SubscriberThread(session, ddf_key(peer, me), self._on_sample, name=peer)
        self._liveliness = session.liveliness().declare_subscriber(
            alive_key(peer), self._on_liveliness, history=True
        )

    # ------------------------------------------------------------------ sending
    def next_seq(self) -> int:
        with self._lock:
            seq = self._next_seq
            self._next_seq += 1
            return seq

    def send(self, frame: FusionMessage | Ack) -> int:
        """Publish one frame; returns its size in bytes."""
        if frame.sender != self.me or frame.recipient != self.peer:
            raise ValueError(f"frame {frame.sender}->{frame.recipient} is not for link {self}")
        data = encode(frame)
        self._publisher.put(data)
        with self._lock:
            self.bytes_sent += len(data)
            self.sent["ack" if isinstance(frame, Ack) else "message"] += 1
        return len(data)

    # ------------------------------------------------------------------ receiving
    def _on_sample(self, sample: Any) -> None:
        data = sample.payload.to_bytes()
        with self._lock:
            self.bytes_received += len(data)
            reason, restarted = self._check(data)
            if reason is not None:
                self.rejected[reason] += 1
                return
            frame = self._frame
            self.received["ack" if isinstance(frame, Ack) else "message"] += 1
        if restarted:
            self._events.put(LinkEvent(self.peer, LinkEventKind.PEER_RESTARTED))
        kind = LinkEventKind.ACK if isinstance(frame, Ack) else LinkEventKind.MESSAGE
        self._events.put(LinkEvent(self.peer, kind, frame))

    def _check(self, data: bytes) -> tuple[str | None, bool]:
        """Reason to reject (or None) and whether the peer started a new epoch."""
        try:
            frame = decode(data)
        except WireFormatError:
            return "malformed", False
        if frame.sender != self.peer or frame.recipient != self.me:
            return "misrouted", False
        restarted = False
        if isinstance(frame, Ack):
            if frame.epoch != self.epoch:
                return "stale_ack", False
        else:
            if self.peer_epoch is not None and frame.epoch < self.peer_epoch:
                return "stale_epoch", False
            if self.peer_epoch is None or frame.epoch > self.peer_epoch:
                restarted = self.peer_epoch is not None
                self.peer_epoch, self._last_seq = frame.epoch, None
            if self._last_seq is not None and frame.seq <= self._last_seq:
                return "replayed", False
            self._last_seq = frame.seq
        self._frame = frame
        return None, restarted

    def _on_liveliness(self, sample: Any) -> None:
        alive = sample.kind == zenoh.SampleKind.PUT
        with self._lock:
            changed = alive != self.peer_alive
            self.peer_alive = alive
        if changed:
            kind = LinkEventKind.PEER_ALIVE if alive else LinkEventKind.PEER_LOST
            self._events.put(LinkEvent(self.peer, kind))

    # ------------------------------------------------------------------ lifecycle
    def stats(self) -> dict[str, Any]:
        with self._lock:
            return {
                "peer": self.peer,
                "epoch": self.epoch,
                "peer_epoch": self.peer_epoch,
                "peer_alive": self.peer_alive,
                "bytes_sent": self.bytes_sent,
                "bytes_received": self.bytes_received,
                "sent": dict(self.sent),
                "received": dict(self.received),
                "rejected": dict(self.rejected),
                **self._receiver.health(),
            }

    def close(self) -> None:
        self._liveliness.undeclare()
        self._receiver.close()
        self._publisher.undeclare()

    def __repr__(self) -> str:
        return f"ZenohLink({self.me}->{self.peer}, epoch {self.epoch})"
