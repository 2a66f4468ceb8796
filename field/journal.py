"""The estimator's input journal: what it consumed, in order (for exact replay).

Live, the node's threads interleave device data and link traffic in an order no one
can reproduce; the estimator is deterministic, so recording *that order* (and the
link frames' bytes, which no driver can re-create) is enough for ``field replay`` to
feed the same inputs again: measurements are re-decoded from the raw device bytes
by the same drivers, and the journal says which one came next.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

MEASUREMENT = "m"
FRAME = "f"
CLOSE_ROUND = "c"
RESTART = "r"
JOB = "j"
RELEASE = "d"


@dataclass(frozen=True)
class JournalEntry:
    stamp: float
    kind: str
    source: str = ""
    index: int = 0
    data: bytes = b""


def digest(value: Any) -> bytes:
    """An 8-byte fingerprint of a measurement (every field, arrays by their bytes).

    Journalled with each measurement, so ``field replay`` proves that the re-decoded
    value is the one the live estimator consumed (and says where it is not).
    """
    h = hashlib.blake2b(type(value).__name__.encode(), digest_size=8)
    if not dataclasses.is_dataclass(value):
        h.update(repr(value).encode())
        return h.digest()
    for f in dataclasses.fields(value):
        item = getattr(value, f.name)
        if isinstance(item, np.ndarray):
            h.update(np.ascontiguousarray(item + 0.0 if item.dtype.kind == "f" else item).tobytes())
        elif dataclasses.is_dataclass(item) and not isinstance(item, type):
            h.update(digest(item))
        elif isinstance(item, float):
            h.update(repr(item + 0.0).encode())  # -0.0 and 0.0 are the same measurement
        else:
            h.update(repr(item).encode())
    return h.digest()


def belief_digest(belief: Any) -> bytes:
    """Fingerprint of an information-form belief (names, Λ, η)."""
    h = hashlib.blake2b(repr(belief.blocks).encode(), digest_size=8)
    h.update(np.ascontiguousarray(belief.information).tobytes())
    h.update(np.ascontiguousarray(belief.information_vector).tobytes())
    return h.digest()


class Journal:
    """Hands each entry to ``sink`` (the recorder) as it happens."""

    def __init__(self, sink: Callable[[JournalEntry], None] | None) -> None:
        self._sink = sink
        self.entries = 0

    def _put(self, entry: JournalEntry) -> None:
        self.entries += 1
        if self._sink is not None:
            self._sink(entry)

    def measurement(self, stamp: float, device: str, index: int, fingerprint: bytes = b"") -> None:
        self._put(JournalEntry(stamp, MEASUREMENT, device, index, fingerprint))

    def frame(self, stamp: float, peer: str, data: bytes) -> None:
        self._put(JournalEntry(stamp, FRAME, peer, 0, data))

    def close_round(self, stamp: float, fingerprint: bytes = b"") -> None:
        self._put(JournalEntry(stamp, CLOSE_ROUND, "", 0, fingerprint))

    def job(self, stamp: float, job_id: int, fingerprint: bytes = b"") -> None:
        """A SLAM job's outcome was applied here (replay runs the job at this point)."""
        self._put(JournalEntry(stamp, JOB, "slam", job_id, fingerprint))

    def release(self, stamp: float) -> None:
        """The estimator processed the detections held so far (a burst's end)."""
        self._put(JournalEntry(stamp, RELEASE))

    def restart(self, stamp: float, peer: str, epoch: int | None) -> None:
        self._put(JournalEntry(stamp, RESTART, peer, int(epoch or 0)))
