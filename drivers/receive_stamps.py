"""Receive stamps of frames that carry no time of their own (CAN).

A CAN frame has no timestamp field; the interface stamps it on receipt (SocketCAN:
the kernel, in ``time.time()`` — the robot's ``SystemClock``; the emulated bus: the
Lynx twin's sim time, ``sim_hw.can_bus``). That stamp does not suffer from the
driver's process reading the socket late, which a read-time stamp does: on a loaded
host frames come in bursts with one read stamp (odometry steps of 0 s, then 0.3 s).

``ReceiveStamper`` uses the interface's stamp when it is on the driver's clock, i.e.
within [now - past_s, now + future_s] (the sim clock a node follows can lag the
emulator's by tens of ms on a loaded host) and not older than the previous stamp
given; otherwise (a remote server's wall clock, an adapter counting from boot) the
read time, never older than the previous stamp. ``counts`` says which was used.
"""

from __future__ import annotations

import math
from collections import Counter


class ReceiveStamper:
    def __init__(self, past_s: float = 1.0, future_s: float = 0.5) -> None:
        self.past_s = past_s
        self.future_s = future_s
        self.counts: Counter[str] = Counter()  # "interface" or "read"
        self._last = -math.inf

    def __call__(self, interface_stamp: float | None, now: float) -> float:
        ts = float(interface_stamp or 0.0)
        if now - self.past_s <= ts <= now + self.future_s and ts >= self._last:
            self.counts["interface"] += 1
        else:
            self.counts["read"] += 1
            ts = max(now, self._last)
        self._last = ts
        return ts
