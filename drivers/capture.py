"""A summary of a recorded capture (pcap, tlog, candump) run through a driver.

``field inspect FILE`` prints one of these; ``--json`` writes ``as_dict()``.
Each driver family provides ``summarize(path) -> CaptureSummary`` for its format.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any


@dataclass
class CaptureSummary:
    """Counts per packet/message type, decoded measurements, rejected inputs with reasons."""

    kind: str
    counts: Counter[str] = field(default_factory=Counter)
    decoded: Counter[str] = field(default_factory=Counter)
    rejected: Counter[str] = field(default_factory=Counter)
    t_start: float | None = None
    t_end: float | None = None
    details: dict[str, Any] = field(default_factory=dict)

    def stamp(self, t: float) -> None:
        """Widen the time span to include ``t``."""
        self.t_start = t if self.t_start is None else min(self.t_start, t)
        self.t_end = t if self.t_end is None else max(self.t_end, t)

    def rates(self) -> dict[str, float]:
        """Mean rate (1/s) per packet/message type over the capture's time span."""
        if self.t_start is None or self.t_end is None or self.t_end <= self.t_start:
            return {}
        span = self.t_end - self.t_start
        return {name: n / span for name, n in self.counts.items()}

    def as_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "counts": dict(self.counts),
            "decoded": dict(self.decoded),
            "rejected": dict(self.rejected),
            "t_start": self.t_start,
            "t_end": self.t_end,
            "rates": self.rates(),
            "details": self.details,
        }
