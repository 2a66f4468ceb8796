"""VLP-16 raw tap and exact replay (drivers.raw); recv bounded under a frozen clock.

Live: the in-process emulator sends real UDP (data and position ports) to the driver on
sim time, with drop/corrupt/truncate/oversize/bad-flag faults and datagrams from a
foreign source (127.0.0.2). Replay of the captured datagrams must give the same scans,
position packets and counters, bit for bit.
"""

from __future__ import annotations

import socket
import threading

import pytest
from velodyne_room_world import RoomWorld

from drivers.raw import RawFrame, RecordingError
from drivers.velodyne import PositionPacket, VelodyneDriver, VelodyneInitError
from estimation.types import LidarScan
from sim_hw.faults import FaultInjector, PacketFaults
from sim_hw.vlp16_emulator import Vlp16Config, Vlp16Emulator, Vlp16Faults


def same(a: LidarScan | PositionPacket, b: LidarScan | PositionPacket) -> bool:
    if isinstance(a, LidarScan) and isinstance(b, LidarScan):
        return (a.stamp, a.frame_id) == (b.stamp, b.frame_id) and (
            a.points.dtype == b.points.dtype and a.points.tobytes() == b.points.tobytes()
        )
    return a == b


def live_run(url: str) -> tuple[list[RawFrame], list, VelodyneDriver, Vlp16Emulator]:
    world = RoomWorld()
    frames: list[RawFrame] = []
    driver = VelodyneDriver(url, clock=lambda: world.t,
                            raw_sink=lambda ch, t, data: frames.append(RawFrame(ch, t, data)))
    cfg = Vlp16Config("husky", driver.data_address, driver.position_address, position_rate_hz=5.0)
    faults = FaultInjector(PacketFaults(drop=0.02, corrupt=0.02, truncate=0.02), seed=1)
    emulator = Vlp16Emulator(world, cfg, faults, Vlp16Faults(oversize=0.01, bad_flag=0.01))
    foreign = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    foreign.bind(("127.0.0.2", 0))
    messages: list = []
    try:
        for i in range(1, 61):
            world.t = 3600.0 + 0.01 * i
            emulator.step(world.t)
            if i % 20 == 0:
                foreign.sendto(bytes(1206), driver.data_address)
            messages += iter(lambda: driver.recv(0.0), None)
    finally:
        emulator.close()
        foreign.close()
        driver.close()
    return frames, messages, driver, emulator


@pytest.mark.parametrize("url", ["udp://127.0.0.1:0?position_port=0&device_ip=127.0.0.1",
                                 "udp://127.0.0.1:0?position_port=0&stamp=host"])
def test_replay_reproduces_live_exactly(url: str) -> None:
    frames, live, driver, emulator = live_run(url)
    scans = [m for m in live if isinstance(m, LidarScan)]
    assert len(scans) >= 4 and any(isinstance(m, PositionPacket) for m in live)
    health = driver.health()
    assert health.rejected["wrong_size"] > 0 and emulator.counts.faults["dropped"] > 0
    if "device_ip" in url:
        assert health.rejected["wrong_source"] == 3
        assert sum(f.channel == "data/foreign" for f in frames) == 3
    query = url.partition("?")[2]
    with VelodyneDriver.from_recording(frames, "replay:?" + query) as replay:
        replayed = list(iter(lambda: replay.recv(1.0), None))
        assert replay.at_end
        assert len(replayed) == len(live) and all(map(same, replayed, live))
        assert replay.health() == health


def test_recording_and_url_errors() -> None:
    with pytest.raises(RecordingError):
        VelodyneDriver.from_recording([RawFrame("can", 0.0, b"")])
    with pytest.raises(VelodyneInitError):
        VelodyneDriver("replay:")  # a replay URL needs the recording


def test_recv_returns_under_a_frozen_clock() -> None:
    with VelodyneDriver("udp://127.0.0.1:0", clock=lambda: 5.0) as driver:
        done = threading.Event()
        result: list[object] = []

        def call() -> None:
            result.append(driver.recv(0.3))
            done.set()

        worker = threading.Thread(target=call)
        worker.start()
        finished = done.wait(10.0)  # real waiting is ~0.3 s
        worker.join(10.0)
    assert finished and result == [None]
