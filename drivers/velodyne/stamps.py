"""Stamp policy: from the packets' µs-past-the-hour timestamps to stack time.

VLP-16 packets carry only microseconds since the top of the hour (§6.1, §6.3),
from GPS/PPS when locked or the sensor's free-running clock otherwise. The hour
comes from the injected clock: the stamp is the instant with that minute/second
within ±30 minutes of ``clock()`` at receipt, as the upstream driver does in
GPS-time mode (§6.4). On the robot the clock is system time (GPS/PTP
disciplined); in emulation it is sim time, which the emulator also uses to
write the timestamps, so stamps equal the sim time of each firing.

The alternative ``host`` policy ignores the packet timestamp and stamps a
packet with ``clock()`` at receipt minus the packet's duration (for sensors
whose clock is not synchronised at all).
"""

from __future__ import annotations

from enum import StrEnum

SECONDS_PER_HOUR = 3600.0


class StampPolicy(StrEnum):
    """How packet stamps are formed (URL query ``stamp=packet|host``)."""

    PACKET = "packet"
    HOST = "host"


def resolve_hour(timestamp_us: int, reference_s: float) -> float:
    """The time nearest ``reference_s`` whose offset past the hour is ``timestamp_us``."""
    past_hour = timestamp_us * 1e-6
    hours = round((reference_s - past_hour) / SECONDS_PER_HOUR)
    return hours * SECONDS_PER_HOUR + past_hour
