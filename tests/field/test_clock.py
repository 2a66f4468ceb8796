"""field's clocks: the system clock, and sim time followed over a real Zenoh session."""

from __future__ import annotations

import multiprocessing
import threading

import pytest

from field.clock import SimClockFollower, SystemClock
from field.priority import zenoh_threads
from sim_hw.clock import CLOCK_KEY, encode_clock


def test_system_clock_sleep_until_and_stop() -> None:
    clock = SystemClock()
    t0 = clock.monotonic()
    assert clock.sleep_until(t0 + 0.02)
    assert clock.monotonic() >= t0 + 0.02
    stop = threading.Event()
    stop.set()
    assert not clock.sleep_until(clock.monotonic() + 10.0, stop)


def test_sim_clock_follows_published_time_and_rejects_bad_messages(zenoh_pair) -> None:
    pub_session, sub_session = zenoh_pair
    follower = SimClockFollower(sub_session)
    publisher = pub_session.declare_publisher(CLOCK_KEY)
    try:
        # Keep publishing until the subscription is connected (route setup is async).
        for _ in range(200):
            publisher.put(encode_clock(1.0, 4.0))
            if follower.wait_started(0.02):
                break
        assert follower.now() == pytest.approx(1.0)
        publisher.put(b"not json")
        publisher.put(encode_clock(0.5, 4.0))  # backwards: rejected
        waiter_done = threading.Event()

        def wait() -> None:
            follower.sleep_until(2.0)
            waiter_done.set()

        thread = threading.Thread(target=wait)
        thread.start()
        publisher.put(encode_clock(2.5, 4.0))
        thread.join(5.0)
        assert waiter_done.is_set()
        assert follower.now() == pytest.approx(2.5)
        assert follower.rejected == 2
        # on a thread of its own, named for runtime.zenoh_realtime
        assert zenoh_threads().get(follower._receiver.native_id) == "zrx-clock"
    finally:
        publisher.undeclare()
        follower.close()
    assert not follower._receiver.alive  # close ends it


def test_sim_clock_mirrors_its_time_into_a_shared_double(zenoh_pair) -> None:
    pub_session, sub_session = zenoh_pair
    follower = SimClockFollower(sub_session)
    publisher = pub_session.declare_publisher(CLOCK_KEY)
    cell = multiprocessing.get_context("spawn").RawValue("d", -1.0)
    try:
        for _ in range(200):
            publisher.put(encode_clock(1.5, 1.0))
            if follower.wait_started(0.02):
                break
        follower.mirror_to(cell)  # the device process's clock (field/device_host.py)
        assert cell.value == 1.5
        publisher.put(encode_clock(0.5, 1.0))  # backwards: rejected, not mirrored
        publisher.put(encode_clock(3.25, 1.0))
        assert follower.sleep_until(3.25)
        assert cell.value == 3.25
    finally:
        publisher.undeclare()
        follower.close()
