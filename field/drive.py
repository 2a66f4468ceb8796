"""A robot's scripted drive: piecewise-constant cmd_vel streamed to the base driver.

Launch configs may script a drive (``drive:`` segments, e.g. for emulated soak runs);
the node streams the current segment's command every ``period`` of its clock, faster
than the base driver's command watchdog, and stops the base when it is told to stop.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from typing import Any

from field.clock import Clock
from field.config import DriveSegment


def stream_drive(
    base: Any,
    segments: Sequence[DriveSegment],
    clock: Clock,
    stop: threading.Event,
    period: float = 0.1,
) -> None:
    """Command ``base`` with the segment in force until ``stop`` is set, then stop it."""
    t = clock.monotonic()
    while not stop.is_set():
        now = clock.monotonic()
        current = [seg for seg in segments if seg.t <= now]
        v, omega = (current[-1].v, current[-1].omega) if current else (0.0, 0.0)
        base.command_velocity(v, omega)
        t = max(t + period, now)
        if not clock.sleep_until(t, stop):
            break
    base.stop()
