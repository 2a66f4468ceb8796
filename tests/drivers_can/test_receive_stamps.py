"""Receive stamps of CAN frames (drivers/receive_stamps.py)."""

from __future__ import annotations

from drivers.receive_stamps import ReceiveStamper


def test_interface_stamps_on_our_clock_are_used_even_when_read_late() -> None:
    stamp = ReceiveStamper()
    # a burst read at 10.30 s of frames the interface stamped 20 ms apart
    got = [stamp(t, 10.30) for t in (10.22, 10.24, 10.26, 10.28)]
    assert got == [10.22, 10.24, 10.26, 10.28]
    assert stamp.counts == {"interface": 4}


def test_stamps_from_another_clock_fall_back_to_the_read_time() -> None:
    stamp = ReceiveStamper(past_s=1.0, future_s=0.05)
    assert stamp(1.7e9, 12.0) == 12.0  # a wall-clock stamp on a sim clock
    assert stamp(0.0, 12.1) == 12.1  # no stamp at all (python-can's default)
    assert stamp(None, 12.2) == 12.2
    assert stamp(12.23, 12.2) == 12.23  # slightly ahead (within future_s): used
    assert stamp(11.0, 12.4) == 12.4  # older than the previous one given: read time
    assert stamp.counts["read"] == 4 and stamp.counts["interface"] == 1


def test_stamps_never_go_backwards() -> None:
    stamp = ReceiveStamper(past_s=1.0, future_s=0.05)
    out = [stamp(10.0, 10.0), stamp(5.0, 10.5), stamp(10.2, 10.3), stamp(10.6, 10.6)]
    assert out == [10.0, 10.5, 10.5, 10.6]  # 10.2 < 10.5 given before: not used
