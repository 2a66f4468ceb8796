"""The stack's clocks: the only place in the project that reads the wall clock.

Everything downstream of ``field`` works on the stamps these clocks hand out, so
the same stack runs at real time on a robot and faster than real time against
``sim_hw`` (DESIGN.md section 2, ``clock: sim`` as ROS ``use_sim_time``).

- ``SystemClock``: seconds since the Unix epoch (stamps that match other hosts'
  logs); ``monotonic()`` for timeouts that must not jump with NTP.
- ``SimClockFollower``: sim time as published by ``sim_hw`` on the Zenoh key
  ``sim/clock``; its "monotonic" time is sim time too, so watchdogs and fusion
  schedules scale with the emulation speed.
"""

from __future__ import annotations

import threading
import time
from typing import Any, Protocol

from drivers.zenoh_receiver import SubscriberThread
from sim_hw.clock import CLOCK_KEY, ClockDecodeError, decode_clock


class Clock(Protocol):
    def now(self) -> float:
        """Stamp for a measurement taken now (s)."""
        ...

    def monotonic(self) -> float:
        """Time for timeouts and schedules (s); never goes backwards."""
        ...

    def sleep_until(self, t: float, stop: threading.Event | None = None) -> bool:
        """Wait until ``monotonic() >= t``; False if ``stop`` was set first."""
        ...


class SystemClock:
    """Wall-clock stamps on a robot."""

    def now(self) -> float:
        return time.time()

    def monotonic(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float, stop: threading.Event | None = None) -> bool:
        stop = stop or threading.Event()
        while True:
            remaining = t - time.monotonic()
            if remaining <= 0:
                return True
            if stop.wait(min(remaining, 0.1)):
                return False


class SimClockFollower:
    """Sim time received on ``sim/clock``; malformed clock messages are counted, ignored.

    Time never runs backwards here: a stale or reordered clock message is counted
    in ``rejected`` and does not move the clock.

    The clock messages (one per sim tick: 200 a second at 1x) are taken from a ring
    channel by a thread named ``zrx-clock`` (drivers/zenoh_receiver.py), which
    ``runtime.zenoh_realtime`` favours: the ring keeps the newest ``RING`` messages
    (only the newest time matters). The thread ends when ``close`` undeclares the
    subscriber or the session closes.
    """

    RING = 16

    def __init__(self, session: Any, key: str = CLOCK_KEY) -> None:
        self._t = 0.0
        self._started = threading.Event()
        self._changed = threading.Condition()
        self.received = 0
        self.rejected = 0
        self._mirror: Any = None
        self._receiver = SubscriberThread(
            session, key, self._on_sample, name="clock", capacity=self.RING, ring=True
        )

    def _on_sample(self, sample: Any) -> None:
        try:
            t = decode_clock(sample.payload.to_bytes())
        except ClockDecodeError:
            self.rejected += 1
            return
        with self._changed:
            if t < self._t:
                self.rejected += 1
                return
            self._t = t
            if self._mirror is not None:
                self._mirror.value = t
            self.received += 1
            self._started.set()
            self._changed.notify_all()

    def mirror_to(self, cell: Any) -> None:
        """Also write every new time into ``cell.value`` (a shared double: the clock of
        the device process, field/device_host.py)."""
        with self._changed:
            self._mirror = cell
            cell.value = self._t

    def wait_started(self, timeout: float) -> bool:
        """Block until the first clock message arrived (wall-clock ``timeout`` seconds)."""
        return self._started.wait(timeout)

    def now(self) -> float:
        return self._t

    def monotonic(self) -> float:
        return self._t

    def sleep_until(self, t: float, stop: threading.Event | None = None) -> bool:
        with self._changed:
            while self._t < t:
                if stop is not None and stop.is_set():
                    return False
                self._changed.wait(0.05)
        return True

    def close(self) -> None:
        self._receiver.close()
