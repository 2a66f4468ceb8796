"""``field inspect`` on small captures written in the test (independent writers:
hand-packed pcap/IPv4/UDP around VLP-16 emulator payloads, pymavlink-encoded tlog
frames, hand-written candump lines), in text and ``--json``."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from field.cli import main
from sim_hw.geometry import Scene
from sim_hw.vlp16_emulator import Vlp16Config, Vlp16Emulator
from sim_hw.world import RobotSetup, World

EPOCH = 1_700_000_000.0


def _ipv4_udp(payload: bytes, dport: int) -> bytes:
    udp = struct.pack(">HHHH", 2368, dport, 8 + len(payload), 0) + payload
    header = struct.pack(">BBHHHBBH4s4s", 0x45, 0, 20 + len(udp), 0, 0, 64, 17, 0,
                         bytes([192, 168, 1, 201]), bytes([192, 168, 1, 100]))  # fmt: skip
    return header + udp


def write_pcap(path: Path, datagrams: list[tuple[float, int, bytes]]) -> None:
    """pcap, link type DLT_RAW (101): raw IPv4 packets."""
    with path.open("wb") as f:
        f.write(struct.pack("<IHHiIII", 0xA1B2C3D4, 2, 4, 0, 0, 65535, 101))
        for t, port, payload in datagrams:
            frame = _ipv4_udp(payload, port)
            sec = int(t)
            f.write(struct.pack("<IIII", sec, round((t - sec) * 1e6), len(frame), len(frame)))
            f.write(frame)


def _vlp16_capture(path: Path) -> int:
    scene = Scene(walls=np.array([[-8, -6, 8, -6, 3], [8, -6, 8, 6, 3], [8, 6, -8, 6, 3],
                                  [-8, 6, -8, -6, 3]], dtype=float))  # fmt: skip
    world = World(scene, [RobotSetup("r1", 0.0, 0.0)])
    datagrams: list[tuple[float, int, bytes]] = []
    config = Vlp16Config("r1", destination=("127.0.0.1", 2368),
                         position_destination=("127.0.0.1", 8308), position_rate_hz=10.0)
    emulator = Vlp16Emulator(world, config,
                             send=lambda p, d: datagrams.append((EPOCH + world.now(), d[1], p)))
    for k in range(1, 26):
        world.step(k * 0.01)
        emulator.step(world.now())
    emulator.close()
    datagrams.insert(5, (datagrams[5][0], 2368, b"\x00" * 100))  # a truncated data packet
    write_pcap(path, datagrams)
    return sum(1 for _, port, p in datagrams if port == 2368 and len(p) == 1206)


def _tlog_capture(path: Path) -> None:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    with path.open("wb") as f:
        for k in range(20):
            t = EPOCH + 0.1 * k
            if k % 10 == 0:
                msg = mav.heartbeat_encode(10, 3, 0, 0, 4)  # rover, ArduPilot
            else:
                msg = mav.gps_raw_int_encode(int(t * 1e6), 3, 400076000, -1052659000, 1624000,
                                             80, 150, 0, 0, 12)  # fmt: skip
            frame = bytearray(msg.pack(mav))
            if k == 7:
                frame[-3] ^= 0x5A  # payload/CRC mismatch
            f.write(struct.pack(">Q", int(t * 1e6)) + bytes(frame))


def _candump_capture(path: Path) -> None:
    lines = []
    for k in range(50):
        t = EPOCH + 0.02 * k
        for can_id in (101, 102, 103, 104):
            for index, value in ((2, 1.5), (3, 0.03 * k)):
                data = struct.pack("<Bf", index, value).hex().upper()
                lines.append(f"({t:.6f}) can0 {(0x7000 << 7) | can_id:08X}#{data}")
    lines.append(f"({EPOCH + 1.0:.6f}) can0 {(0x7000 << 7) | 101:08X}#020000")  # DLC 3
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def captures(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("captures")
    paths = {"pcap": root / "lidar.pcap", "tlog": root / "gps.tlog", "can": root / "base.log"}
    _vlp16_capture(paths["pcap"])
    _tlog_capture(paths["tlog"])
    _candump_capture(paths["can"])
    return paths


def _json(path: Path, capsys: pytest.CaptureFixture[str]) -> dict:
    assert main(["inspect", str(path), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_inspect_pcap(captures: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    summary = _json(captures["pcap"], capsys)
    assert summary["kind"] == "velodyne-vlp16"
    assert summary["decoded"].get("LidarScan", 0) >= 1
    assert sum(summary["rejected"].values()) == 1
    assert summary["t_end"] > summary["t_start"] >= 0
    assert main(["inspect", str(captures["pcap"])]) == 0
    text = capsys.readouterr().out
    assert "velodyne-vlp16" in text and "rejected:" in text and "time span:" in text


def test_inspect_tlog(captures: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    summary = _json(captures["tlog"], capsys)
    assert summary["kind"] == "tlog"
    assert summary["counts"].get("HEARTBEAT") == 2
    assert summary["counts"].get("GPS_RAW_INT") == 17
    assert summary["decoded"].get("GpsFix") == 17
    assert sum(summary["rejected"].values()) >= 1
    # fixes stamped from 0.1 s to 1.9 s
    assert summary["rates"]["GPS_RAW_INT"] == pytest.approx(17 / 1.8, rel=0.05)
    assert main(["inspect", str(captures["tlog"])]) == 0
    assert "GPS_RAW_INT" in capsys.readouterr().out


def test_inspect_candump(captures: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    summary = _json(captures["can"], capsys)
    assert summary["kind"] == "can"
    assert summary["counts"]["FEEDBACK"] == 400
    assert summary["decoded"].get("WheelOdometry", 0) >= 1
    assert summary["rejected"] == {"wrong_dlc": 1}
    assert summary["t_end"] - summary["t_start"] == pytest.approx(1.0)
    assert main(["inspect", str(captures["can"])]) == 0
    assert "WheelOdometry" in capsys.readouterr().out


def test_inspect_unknown_and_missing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    junk = tmp_path / "notes.txt"
    junk.write_text("hello\n")
    assert main(["inspect", str(junk)]) == 2
    assert "not a pcap/pcapng file" in capsys.readouterr().err
    assert main(["inspect", str(tmp_path / "absent.pcap")]) == 2
    assert "no such file" in capsys.readouterr().err
    fake = tmp_path / "bad.pcap"
    fake.write_bytes(bytes.fromhex("d4c3b2a1") + b"\x00" * 3)  # pcap magic, truncated header
    assert main(["inspect", str(fake)]) == 2
    assert "driver cannot read it" in capsys.readouterr().err
