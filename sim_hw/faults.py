"""Fault injection for emulated devices: drop, delay, corrupt or truncate what they send.

One ``FaultInjector`` per emulated link; its settings can change while the
emulator runs (soak tests script them). Seeded, so a faulty run is reproducible.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np


@dataclass
class PacketFaults:
    """Probabilities per packet (0 disables each fault) and the delay applied."""

    drop: float = 0.0
    corrupt: float = 0.0
    truncate: float = 0.0
    delay: float = 0.0
    delay_s: float = 0.05

    def validate(self) -> None:
        for name in ("drop", "corrupt", "truncate", "delay"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"fault probability {name}={p} must be within [0, 1]")
        if self.delay_s < 0:
            raise ValueError(f"delay_s={self.delay_s} must be >= 0")


class FaultInjector:
    """Decides the fate of each outgoing packet.

    ``apply(payload)`` returns ``None`` when the packet is dropped, otherwise the
    (possibly corrupted or truncated) bytes and the delay in seconds before sending.
    Counters say how many packets each fault touched.
    """

    def __init__(self, faults: PacketFaults | None = None, seed: int = 0) -> None:
        self._faults = faults or PacketFaults()
        self._faults.validate()
        self._rng = np.random.default_rng(seed)
        self._lock = threading.Lock()
        self.counts = {"dropped": 0, "corrupted": 0, "truncated": 0, "delayed": 0}

    @property
    def faults(self) -> PacketFaults:
        return self._faults

    def configure(self, faults: PacketFaults) -> None:
        faults.validate()
        with self._lock:
            self._faults = faults

    def apply(self, payload: bytes) -> tuple[bytes, float] | None:
        with self._lock:
            f = self._faults
            r = self._rng.random(4)
            if r[0] < f.drop:
                self.counts["dropped"] += 1
                return None
            data = bytearray(payload)
            if data and r[1] < f.corrupt:
                i = int(self._rng.integers(len(data)))
                data[i] ^= 1 << int(self._rng.integers(8))
                self.counts["corrupted"] += 1
            if len(data) > 1 and r[2] < f.truncate:
                data = data[: int(self._rng.integers(1, len(data)))]
                self.counts["truncated"] += 1
            delay = 0.0
            if r[3] < f.delay:
                delay = f.delay_s
                self.counts["delayed"] += 1
            return bytes(data), delay
