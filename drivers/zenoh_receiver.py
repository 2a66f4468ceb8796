"""A Zenoh subscriber whose samples a named thread of ours takes, not zenoh-python's.

zenoh-python runs a subscriber's Python callback on a thread of its own
(``zenoh.handlers.Callback``, ``indirect=True`` by default), not on Zenoh's receive
thread: an unnamed thread at normal scheduling. A robot node that runs its estimator
at ``SCHED_FIFO`` (field/priority.py) could not tell that thread from its others, so
it ran below the estimator: a detection waited there, for a CPU and the GIL, until the
estimator was done with what it was doing. In ad hoc runs of benchmarks/field.py's
1x row with the robot configs' runtime on a quiet host, the "transit in" (put → the
node's callback) was p99 19-22 ms in three runs; with the samples taken here, on
threads the node favours, 5-9 ms in two.

``SubscriberThread`` declares the subscriber with a channel handler instead: Zenoh's
receive thread only pushes the sample into the channel (no Python, no GIL), and a
thread named ``name`` (``/proc/thread-self/comm``) takes it (``recv`` waits without
the GIL) and calls ``on_sample``. The name is what lets ``runtime.zenoh_realtime``
give the thread Zenoh's own priority (``field.priority.ZENOH_THREAD``: names starting
``zrx-``). ``on_sample`` must not block for long: the channel holds ``capacity``
samples, then Zenoh's receive thread waits (a FIFO channel never drops; a ring channel,
for a stream where only the newest matters, drops the oldest). An exception it raises
is counted (``errors``, ``last_error``) and the thread goes on with the next sample,
as Zenoh does with a callback's. The thread ends when the subscriber is undeclared
(``close``) or the session closes.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

#: the prefix of every receiving thread's name (field/priority.py favours them)
THREAD_PREFIX = "zrx-"
#: samples a FIFO channel holds before Zenoh's receive thread waits for ours
CAPACITY = 256


def name_thread(name: str) -> None:
    """Name the calling thread ``name`` (``/proc/thread-self/comm``; at most 15 bytes)."""
    Path("/proc/thread-self/comm").write_text(name[:15])


class SubscriberThread:
    """``on_sample(sample)`` for every sample on ``key``, on a thread named
    ``zrx-<name>``; ``ring``: keep only the newest ``capacity`` samples waiting."""

    def __init__(
        self,
        session: Any,
        key: str,
        on_sample: Callable[[Any], None],
        *,
        name: str,
        capacity: int = CAPACITY,
        ring: bool = False,
    ) -> None:
        import zenoh

        channel = zenoh.handlers.RingChannel if ring else zenoh.handlers.FifoChannel
        self.name = f"{THREAD_PREFIX}{name}"[:15]
        self.errors = 0
        self.last_error = ""
        self._on_sample = on_sample
        self._subscriber = session.declare_subscriber(key, channel(capacity))
        self._thread = threading.Thread(
            target=self._take, args=(self._subscriber.handler, zenoh.ZError),
            name=self.name, daemon=True,
        )  # fmt: skip
        self._thread.start()

    @property
    def native_id(self) -> int | None:
        """The receiving thread's Linux thread id (None before it started)."""
        return self._thread.native_id

    @property
    def alive(self) -> bool:
        """True until the subscriber is undeclared and its channel emptied."""
        return self._thread.is_alive()

    def health(self) -> dict[str, object]:
        """``receiver_errors`` and ``last_receiver_error`` once ``on_sample`` raised."""
        if not self.errors:
            return {}
        return {"receiver_errors": self.errors, "last_receiver_error": self.last_error}

    def _take(self, handler: Any, closed: type[Exception]) -> None:
        """Every sample until the channel closes (``closed``: Zenoh's error for an empty,
        closed channel). ``handler.recv`` (not the subscriber's: that one cannot be
        undeclared under) waits without the GIL."""
        name_thread(self.name)
        while True:
            try:
                sample = handler.recv()
            except closed:
                return
            try:
                self._on_sample(sample)
            except Exception as exc:  # kept for health, as Zenoh prints a callback's
                self.errors += 1
                self.last_error = repr(exc)

    def close(self, timeout: float = 2.0) -> None:
        """Undeclare the subscriber; the thread ends once the channel is empty (waited
        for up to ``timeout`` s, unless called from that thread)."""
        self._subscriber.undeclare()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout)
