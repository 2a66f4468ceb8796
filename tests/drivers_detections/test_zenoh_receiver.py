"""drivers.zenoh_receiver: a subscriber's samples on a named thread of ours, over a real
Zenoh session pair on loopback."""

from __future__ import annotations

import threading
import time
from typing import Any

from drivers.zenoh_receiver import SubscriberThread
from field.priority import zenoh_threads

KEY = "test/receiver"


def _wait(condition: Any, timeout: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def _connected(publisher: Any, receiver: SubscriberThread, got: list[bytes]) -> None:
    """Put probes until one arrives (the sessions connect asynchronously)."""
    assert _wait(lambda: publisher.put(b"probe") or bool(got)), "no sample arrived"
    time.sleep(0.1)
    got.clear()


def test_samples_arrive_in_order_on_the_named_thread_that_priority_favours(zenoh_pair) -> None:
    pub_session, sub_session = zenoh_pair
    got: list[bytes] = []
    threads: set[int] = set()

    def on_sample(sample: Any) -> None:
        threads.add(threading.get_native_id())
        got.append(sample.payload.to_bytes())

    receiver = SubscriberThread(sub_session, KEY, on_sample, name="test")
    publisher = pub_session.declare_publisher(KEY)
    try:
        _connected(publisher, receiver, got)
        for i in range(300):  # more than the FIFO channel holds: none may be lost
            publisher.put(f"{i}".encode())
        assert _wait(lambda: len(got) >= 300)
        assert got == [f"{i}".encode() for i in range(300)]
        assert threads == {receiver.native_id}
        # named zrx-test: field.priority counts it with Zenoh's threads
        assert zenoh_threads().get(receiver.native_id) == "zrx-test"
    finally:
        publisher.undeclare()
        receiver.close()
    assert not receiver.alive  # close ends the thread


def test_an_exception_in_on_sample_is_counted_and_the_next_sample_still_arrives(
    zenoh_pair,
) -> None:
    pub_session, sub_session = zenoh_pair
    got: list[bytes] = []

    def on_sample(sample: Any) -> None:
        data = sample.payload.to_bytes()
        if data == b"bad":
            raise ValueError("cannot take this one")
        got.append(data)

    receiver = SubscriberThread(sub_session, KEY, on_sample, name="test")
    publisher = pub_session.declare_publisher(KEY)
    try:
        _connected(publisher, receiver, got)
        assert receiver.health() == {}
        publisher.put(b"bad")
        publisher.put(b"good")
        assert _wait(lambda: got == [b"good"])
        assert receiver.health() == {
            "receiver_errors": 1,
            "last_receiver_error": "ValueError('cannot take this one')",
        }
        assert receiver.alive
    finally:
        publisher.undeclare()
        receiver.close()


def test_a_ring_keeps_only_the_newest_samples_while_on_sample_is_busy(zenoh_pair) -> None:
    pub_session, sub_session = zenoh_pair
    got: list[bytes] = []
    holding, release = threading.Event(), threading.Event()

    def on_sample(sample: Any) -> None:
        data = sample.payload.to_bytes()
        if data == b"hold":
            holding.set()
            release.wait(5.0)
        got.append(data)

    receiver = SubscriberThread(sub_session, KEY, on_sample, name="ring", capacity=2, ring=True)
    publisher = pub_session.declare_publisher(KEY)
    try:
        _connected(publisher, receiver, got)
        publisher.put(b"hold")
        assert holding.wait(5.0)
        for i in range(10):
            publisher.put(f"{i}".encode())
        time.sleep(0.3)
        release.set()
        assert _wait(lambda: got[-1:] == [b"9"])
        assert got[0] == b"hold" and b"0" not in got
        assert len(got) <= 4  # 'hold', then the two newest (and one taken meanwhile)
    finally:
        publisher.undeclare()
        receiver.close()
