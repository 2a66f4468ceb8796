"""pcap round trip: emulator packets written by an independent pcap writer, replayed
through the driver, give the same points as the live UDP path; ``summarize``."""

from __future__ import annotations

import socket
from pathlib import Path

import numpy as np
import pytest
from test_velodyne_driver import drain, hour_clock
from velodyne_pcap_writer import LINKTYPE_ETHERNET, LINKTYPE_RAW, arp_frame, udp_frame, write_pcap
from velodyne_room_world import RoomWorld

from drivers.velodyne import PositionPacket, VelodyneDriver, VelodyneInitError, summarize
from estimation.types import LidarScan
from sim_hw.vlp16_emulator import Vlp16Config, Vlp16Emulator

T0 = 7300.0  # sim seconds: 100 s past an hour


def emulate(duration: float) -> list[tuple[float, bytes, int]]:
    """(sim time, payload, destination port) of everything the emulator sent."""
    world = RoomWorld()
    sent: list[tuple[float, bytes, int]] = []
    config = Vlp16Config("husky", ("127.0.0.1", 2368), ("127.0.0.1", 8308),
                         mount_xyz=(0.2, 0.0, 0.5), position_rate_hz=10.0)  # fmt: skip
    emulator = Vlp16Emulator(world, config, send=lambda p, d: sent.append((world.t, p, d[1])))
    for i in range(round(duration / 0.01) + 1):
        world.t = T0 + 0.01 * i
        emulator.step(world.t)
    return sent


@pytest.fixture(scope="module")
def traffic() -> list[tuple[float, bytes, int]]:
    return emulate(0.45)


def live_udp(traffic: list[tuple[float, bytes, int]]) -> list[LidarScan | PositionPacket]:
    out: list[LidarScan | PositionPacket] = []
    url = "udp://127.0.0.1:0?position_port=0"
    with (
        VelodyneDriver(url, clock=hour_clock(T0)) as driver,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx,
    ):
        ports = {2368: driver.data_address, 8308: driver.position_address}
        for i, (_, payload, port) in enumerate(traffic):
            tx.sendto(payload, ports[port])
            if i % 16 == 15:
                out += drain(driver)
        out += drain(driver, timeout=0.2)
    return out


@pytest.mark.parametrize("link", [LINKTYPE_ETHERNET, LINKTYPE_RAW])
def test_pcap_replay_equals_live_udp(
    tmp_path: Path, traffic: list[tuple[float, bytes, int]], link: int
) -> None:
    path = tmp_path / "vlp16.pcap"
    frames = [(t, udp_frame(payload, port, link=link)) for t, payload, port in traffic]
    write_pcap(path, frames, link)
    with VelodyneDriver(f"pcap:{path}") as driver:
        replayed = list(driver)
        assert driver.at_end and driver.recv() is None
    live = live_udp(traffic)
    replay_scans = [m for m in replayed if isinstance(m, LidarScan)]
    live_scans = [m for m in live if isinstance(m, LidarScan)]
    assert len(replay_scans) == len(live_scans) == 3
    for a, b in zip(replay_scans, live_scans, strict=True):
        assert a.stamp == b.stamp
        np.testing.assert_array_equal(a.points, b.points)
    positions = [m for m in replayed if isinstance(m, PositionPacket)]
    assert len(positions) == 5 and all(p.gprmc is not None for p in positions)
    assert positions[1].stamp == pytest.approx(T0 + 0.1, abs=1e-6)


def test_summarize_counts_every_datagram(
    tmp_path: Path, traffic: list[tuple[float, bytes, int]]
) -> None:
    frames = [(t, udp_frame(payload, port)) for t, payload, port in traffic]
    frames.insert(5, (T0, arp_frame()))
    frames.insert(9, (T0, udp_frame(b"hello", 9999)))
    frames.insert(40, (T0 + 0.01, udp_frame(traffic[3][1][:600], 2368)))
    path = tmp_path / "mixed.pcap"
    write_pcap(path, frames, LINKTYPE_ETHERNET)
    summary = summarize(path)
    n_data = sum(1 for _, _, port in traffic if port == 2368)
    assert summary.kind == "velodyne-vlp16"
    assert summary.counts == {"data": n_data + 1, "position": 5, "other": 1, "not_udp": 1}
    assert summary.rejected == {"wrong_size": 1, "not_ip": 1}
    assert summary.decoded == {"LidarScan": 3, "PositionPacket": 5}
    assert summary.t_start == pytest.approx(T0, abs=1e-6)
    assert summary.as_dict()["details"]["gprmc_valid_fixes"] == 5


def test_garbage_file_is_an_init_error(tmp_path: Path) -> None:
    path = tmp_path / "junk.pcap"
    path.write_bytes(b"this is not a capture" * 4)
    with pytest.raises(VelodyneInitError, match="not a pcap"):
        VelodyneDriver(f"pcap:{path}")
