"""Husky base raw tap and exact replay (drivers.raw, drivers.can_frame); bounded recv waits."""

from __future__ import annotations

import itertools
import struct
import threading

import can
import pytest
from can_test_world import UnicycleWorld

from drivers import can_frame
from drivers.husky_base import HuskyBase, HuskyBaseConfig, HuskyReplayError
from drivers.husky_health import BaseHealth
from drivers.raw import RawFrame, RecordingError
from estimation.types import WheelOdometry
from sim_hw.lynx_emulator import LynxEmulator

_names = itertools.count()
FRAME_EVENTS = {"power_reset", "flags", "bus_off", "bus_restarted"}


def live_run() -> tuple[list[RawFrame], list[WheelOdometry | BaseHealth], HuskyBase]:
    """Drive the base 3 s of sim time with every fault the emulator and a third node inject."""
    channel = f"husky-replay-{next(_names)}"
    world = UnicycleWorld()
    emulator = LynxEmulator(world, world.robot_id, can.Bus(interface="virtual", channel=channel))
    other = can.Bus(interface="virtual", channel=channel)  # another node on the bus
    frames: list[RawFrame] = []
    driver = HuskyBase(
        f"virtual:{channel}", world.now, HuskyBaseConfig(stream_hz=0.0),
        raw_sink=lambda ch, t, data: frames.append(RawFrame(ch, t, data)),
    )  # fmt: skip
    faults = {
        0.4: lambda: emulator.inject_wrong_dlc(), 0.5: lambda: emulator.inject_bad_index(),
        0.6: lambda: emulator.inject_unknown_id(), 0.7: lambda: emulator.inject_error_frame(0x20),
        0.9: lambda: emulator.inject_error_frame(0x40),
        1.1: lambda: emulator.inject_error_frame(0x100),
        1.3: lambda: emulator.power_reset(102), 1.6: lambda: emulator.set_flags(101, warning=4),
        1.8: lambda: emulator.silence(103, 0.3, world.t),
        2.2: lambda: other.send(can.Message(arbitration_id=0x123, is_extended_id=False, data=b"x")),
        2.3: lambda: other.send(can.Message(arbitration_id=0x200065, is_remote_frame=True, dlc=8)),
        2.4: lambda: other.send(can.Message(arbitration_id=0x200065, is_fd=True, data=bytes(12))),
    }  # fmt: skip
    values: list[WheelOdometry | BaseHealth] = []
    try:
        for step in range(600):
            world.advance((step + 1) * 0.005)
            if (hook := faults.get(round(world.t, 3))) is not None:
                hook()
            if step % 10 == 0 and world.t < 2.6:
                driver.command_velocity(0.4, 0.2)
            emulator.step(world.t)
            while (value := driver.recv(0.0)) is not None:
                values.append(value)
    finally:
        driver.close()
        emulator.close()
        other.shutdown()
    return frames, values, driver


def frame_events(values: list[WheelOdometry | BaseHealth]) -> list[tuple]:
    return [(v.stamp, v.reason, v.frames, v.rejected, v.error_classes, v.bus_off)
            for v in values if isinstance(v, BaseHealth) and v.reason in FRAME_EVENTS]  # fmt: skip


def test_replay_reproduces_live_exactly() -> None:
    frames, live, live_driver = live_run()
    replay = HuskyBase.from_recording(frames)
    replayed = []
    while (value := replay.recv()) is not None:
        replayed.append(value)
    assert replay.at_end
    live_odo = [v for v in live if isinstance(v, WheelOdometry)]
    assert len(live_odo) > 100
    assert [v for v in replayed if isinstance(v, WheelOdometry)] == live_odo  # bit-identical
    events = frame_events(live)
    assert frame_events(replayed) == events
    assert {e[1] for e in events} == FRAME_EVENTS
    assert replay.rejected == live_driver.rejected
    assert replay.frames == live_driver.frames
    assert replay.error_classes == live_driver.error_classes
    assert live_driver.rejected == {"wrong_dlc": 1, "index_out_of_range": 1, "unknown_id": 2,
                                    "error_frame": 3, "standard_id": 1, "remote_frame": 1}
    replay.close()


def test_error_rtr_and_fd_frames_round_trip_as_socketcan_bytes() -> None:
    err = can.Message(arbitration_id=0x40, is_error_frame=True, is_extended_id=False,
                      data=bytes([0, 0, 0, 0, 0, 0, 0, 0]))  # fmt: skip
    raw = can_frame.pack(err)
    assert len(raw) == 16 and struct.unpack_from("<I", raw)[0] == can_frame.CAN_ERR_FLAG | 0x40
    rtr = can.Message(arbitration_id=0x1ABCDE, is_remote_frame=True, dlc=6)
    raw = can_frame.pack(rtr)
    assert raw[:5] == struct.pack("<IB", 0x1ABCDE | can_frame.CAN_EFF_FLAG | 0x40000000, 6)
    data = can.Message(arbitration_id=0x200065, data=b"\x01\x02\x03")
    assert can_frame.pack(data) == struct.pack("<IBBBB8s", 0x80200065, 3, 0, 0, 0, b"\x01\x02\x03")
    for msg in (err, rtr, data, can.Message(arbitration_id=5, is_fd=True, data=bytes(range(20)))):
        back = can_frame.unpack(can_frame.pack(msg))
        assert (back.arbitration_id, back.is_extended_id, back.is_remote_frame,
                back.is_error_frame, back.dlc, bytes(back.data)) == (
                msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame,
                msg.is_error_frame, msg.dlc, bytes(msg.data))  # fmt: skip
    with pytest.raises(can_frame.CanFrameError):
        can_frame.unpack(bytes(15))


def test_replay_sends_nothing_and_rejects_bad_recordings() -> None:
    replay = HuskyBase.from_recording([], HuskyBaseConfig(stream_hz=20.0))
    assert replay._thread is None  # no command stream in replay
    with pytest.raises(HuskyReplayError):
        replay.command_velocity(0.1, 0.0)
    with pytest.raises(HuskyReplayError):
        replay.send(can.Message(arbitration_id=1))
    assert replay.recv(1.0) is None and replay.at_end
    replay.close()
    with pytest.raises(RecordingError):
        HuskyBase.from_recording([RawFrame("mavlink", 0.0, bytes(16))])


def test_recv_returns_under_a_frozen_clock() -> None:
    """The sim clock stopped and the bus went quiet: recv(timeout) still returns."""
    channel = f"husky-frozen-{next(_names)}"
    driver = HuskyBase(f"virtual:{channel}", lambda: 42.0, HuskyBaseConfig(stream_hz=0.0))
    done = threading.Event()
    result: list[object] = []

    def call() -> None:
        result.append(driver.recv(0.3))
        done.set()

    worker = threading.Thread(target=call)
    worker.start()
    finished = done.wait(10.0)  # generous: real waiting is ~0.3 s
    worker.join(10.0)
    driver.close()
    assert finished and result == [None]
