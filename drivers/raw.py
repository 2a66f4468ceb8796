"""Raw taps and exact replay: the bytes every driver received, and how to feed them back.

One signature for every driver (DESIGN.md section 7, "raw device bytes for exact replay"):

    RawSink = Callable[[str, float, bytes], None]    # (channel, stamp, data)

A driver given ``raw_sink=`` calls it once per frame / datagram / chunk / payload it
receives, *before* decoding it, malformed ones included, with the receive stamp read
from its injected clock and the exact bytes. The stamp is the same float the driver then
uses as that input's receive time, so nothing else is needed to reproduce it.

Channels (one per socket or stream; constants below):

===================  ============  ===========================================
driver               channel       bytes
===================  ============  ===========================================
``HuskyBase``        ``can``       Linux ``struct can_frame`` (16 bytes), error
                                   frames included; ``struct canfd_frame`` (72
                                   bytes) for a frame with more than 8 data bytes
``Autopilot``        ``mavlink``   one link read: a UDP datagram, a TCP or serial
                                   chunk, exactly as the OS returned it
``VelodyneDriver``   ``data``,     one UDP datagram on the data / position port;
                     ``position``  a datagram from a source other than
                                   ``device_ip`` gets the suffix ``/foreign``
``DetectionBus``     ``detections``  one Zenoh sample payload
===================  ============  ===========================================

Replay: each driver has ``from_recording(frames, ...)`` taking ``RawFrame``-like
``(channel, stamp, data)`` triples in receive order. Its clock is a ``ReplayClock``
that reads the stamp of the last frame handed to the driver, so decoded values and
counters are the same as live, bit for bit. A replayed driver sends nothing: commands
raise the driver's read-only/replay error and command streams (watchdogs, heartbeats,
rate requests) are off. ``recv`` on a replay never waits: it returns ``None`` once the
recording is exhausted (``at_end`` is then set).

Receive timeouts (all drivers): ``recv(timeout)`` returns ``None`` when ``timeout``
seconds have passed on the injected clock, *or* when the driver has spent ``timeout``
seconds in OS-level waits (``select``, socket/queue timeouts) that returned nothing.
The second bound needs no clock read: it sums the wait limits of idle waits, each capped
at ``RecvBudget.slice_s``. So under a sim clock that stopped (sim_hw exited, the link
went quiet) ``recv(timeout)`` still returns after about ``timeout`` of real waiting. A
link that keeps delivering bytes which never complete a value is bounded by the injected
clock only.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator
from typing import NamedTuple

RawSink = Callable[[str, float, bytes], None]

CAN_CHANNEL = "can"
MAVLINK_CHANNEL = "mavlink"
VELODYNE_DATA_CHANNEL = "data"
VELODYNE_POSITION_CHANNEL = "position"
FOREIGN_SUFFIX = "/foreign"
DETECTIONS_CHANNEL = "detections"


class RawFrame(NamedTuple):
    """One recorded input: the channel it came on, its receive stamp, its exact bytes."""

    channel: str
    stamp: float
    data: bytes


class RecordingError(ValueError):
    """A recording that a driver cannot replay (unknown channel, bad frame)."""


class ReplayClock:
    """The injected clock of a replayed driver: the stamp of the last frame read."""

    def __init__(self, start: float = 0.0) -> None:
        self.t = start

    def __call__(self) -> float:
        return self.t


class Recording:
    """Recorded frames in order, advancing a ``ReplayClock`` as each one is taken.

    ``channels`` lists the channels the driver knows; any other raises
    ``RecordingError`` when the recording is built, before anything is replayed.
    """

    def __init__(self, frames: Iterable[tuple[str, float, bytes]], channels: Iterable[str]) -> None:
        known = set(channels)
        self._frames: list[RawFrame] = []
        for channel, stamp, data in frames:
            if channel not in known:
                raise RecordingError(f"channel {channel!r} is not one of {sorted(known)}")
            if not math.isfinite(stamp):
                raise RecordingError(f"frame stamp {stamp!r} is not finite")
            self._frames.append(RawFrame(channel, float(stamp), bytes(data)))
        self.clock = ReplayClock(self._frames[0].stamp if self._frames else 0.0)
        self._next = 0

    def __len__(self) -> int:
        return len(self._frames)

    @property
    def exhausted(self) -> bool:
        return self._next >= len(self._frames)

    def take(self) -> RawFrame | None:
        """The next frame (the clock now reads its stamp), or ``None`` at the end."""
        if self.exhausted:
            return None
        frame = self._frames[self._next]
        self._next += 1
        self.clock.t = frame.stamp
        return frame

    def __iter__(self) -> Iterator[RawFrame]:
        while (frame := self.take()) is not None:
            yield frame


class RecvBudget:
    """When one ``recv(timeout)`` call gives up (see the module docstring).

    ``wait()`` is the limit for the next OS-level wait; report an idle one (it returned
    nothing) with ``idle(waited)``; ``expired()`` is true once the injected clock passed
    the deadline or the idle waits add up to ``timeout``. ``timeout=None`` never expires.
    """

    def __init__(
        self, clock: Callable[[], float], timeout: float | None, slice_s: float = 0.05
    ) -> None:
        self._clock = clock
        self.slice_s = slice_s
        self._timeout = math.inf if timeout is None else max(0.0, timeout)
        self._deadline = clock() + self._timeout
        self._idle = 0.0
        self._polled = False

    def wait(self) -> float:
        left = min(self._timeout - self._idle, self._deadline - self._clock())
        return max(0.0, min(self.slice_s, left))

    def idle(self, waited: float) -> None:
        self._idle += waited
        self._polled = True

    def expired(self) -> bool:
        """True when time is up; a zero timeout still gets one non-blocking poll."""
        if self._timeout == 0.0:
            return self._polled
        return self._idle >= self._timeout or self._clock() >= self._deadline
