"""Autopilot raw tap and exact replay (drivers.raw); recv bounded under a frozen clock.

Live: an in-process ``AutopilotEmulator`` stepped on sim time sends over loopback UDP to
the driver, with packet faults, garbage bytes, a foreign system and a heartbeat outage.
Replay: the chunks the driver's ``raw_sink`` captured, fed back through
``Autopilot.from_recording``; values and counters must be bit-identical.
"""

from __future__ import annotations

import dataclasses
import socket
import struct
import threading
import time
from typing import Any

import numpy as np
import pytest
from mavlink_world import ParkedRobotWorld
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from drivers.autopilot import Autopilot, AutopilotReadOnlyError, SigningConfig
from drivers.raw import RawFrame
from estimation.types import GpsFix, ImuSample
from sim_hw.autopilot_emulator import AutopilotEmulator
from sim_hw.faults import FaultInjector, PacketFaults

KEY = b"s" * 32


def fingerprint(value: Any) -> tuple:
    """Every field's exact bits (floats and arrays as bytes), to compare values exactly."""
    out: list[Any] = [type(value).__name__]
    for f in dataclasses.fields(value):
        v = getattr(value, f.name)
        if isinstance(v, np.ndarray):
            out.append((v.dtype.str, v.shape, v.tobytes()))
        elif isinstance(v, float):
            out.append(struct.pack("<d", v))
        else:
            out.append(v)
    return tuple(out)


def counters(link: Autopilot) -> dict[str, Any]:
    h = dataclasses.asdict(link.health())
    h.pop("heartbeat_ok"), h.pop("last_heartbeat_age")
    return h


@pytest.mark.parametrize("signed", [False, True])
def test_replay_reproduces_live_exactly(signed: bool) -> None:
    world = ParkedRobotWorld()
    frames: list[RawFrame] = []
    signing = SigningConfig(KEY, link_id=2) if signed else None
    live = Autopilot("udpin:127.0.0.1:0", world.now, heartbeat_timeout=1.5, signing=signing,
                     raw_sink=lambda ch, t, data: frames.append(RawFrame(ch, t, data)))
    faults = FaultInjector(PacketFaults(drop=0.05, corrupt=0.1, truncate=0.05), seed=5)
    emulator = AutopilotEmulator(world, "husky", udp_port=live.local_address[1], faults=faults,
                                 signing_key=KEY if signed else None,
                                 unix_epoch_s=time.time())  # fmt: skip
    foreign = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other = mavlink2.MAVLink(None, srcSystem=42, srcComponent=1)
    values: list[GpsFix | ImuSample] = []
    try:
        emulator.set_rate("HIGHRES_IMU", 50.0, 0.0)
        emulator.set_rate("ATTITUDE", 10.0, 0.0)
        emulator.set_rate("GPS_RAW_INT", 5.0, 0.0)
        for step in range(400):
            world.t = (step + 1) * 0.01
            if step % 50 == 7:
                emulator.inject_garbage(23)
            if step == 100:
                foreign.sendto(other.heartbeat_encode(10, 3, 0, 0, 4).pack(other),
                               live.local_address)  # fmt: skip
            emulator.heartbeat_enabled = not 100 <= step < 300
            emulator.step(world.t)
            while (value := live.recv(timeout=0.0)) is not None:
                values.append(value)
        # drain what is still in flight on the loopback socket (a loaded machine delivers
        # late; polling with timeout 0 inside the loop can leave most of it unread)
        while (value := live.recv(timeout=0.2)) is not None:
            values.append(value)
    finally:
        emulator.close()
        foreign.close()
        live.close()
    live_counts = counters(live)
    assert live_counts["heartbeat_losses"] == 1
    if signed:  # the foreign heartbeat is unsigned; corrupted frames fail signatures too
        assert live_counts["rejected"]["signature"] > 1
    else:
        assert live_counts["rejected"]["foreign_system"] == 1
    assert live_counts["rejected"]["garbage"] > 0 and faults.counts["corrupted"] > 3
    assert sum(isinstance(v, GpsFix) for v in values) > 2 and len(values) > 100

    with Autopilot.from_recording(frames, heartbeat_timeout=1.5, signing=signing) as replay:
        replayed = list(iter(lambda: replay.recv(1.0), None))
        assert replay.at_end
        assert [fingerprint(v) for v in replayed] == [fingerprint(v) for v in values]
        assert counters(replay) == live_counts
        with pytest.raises(AutopilotReadOnlyError):
            replay.request_message_rates({"HIGHRES_IMU": 10.0})


def test_recv_returns_under_a_frozen_clock() -> None:
    with Autopilot("udpin:127.0.0.1:0", lambda: 7.0) as link:
        done = threading.Event()
        result: list[object] = []

        def call() -> None:
            result.append(link.recv(0.3))
            done.set()

        worker = threading.Thread(target=call)
        worker.start()
        finished = done.wait(10.0)  # real waiting is ~0.3 s
        worker.join(10.0)
    assert finished and result == [None]
