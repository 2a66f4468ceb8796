"""MAVLink messages/s parsed and decoded by ``drivers.autopilot.Autopilot`` from a tlog.

Builds a .tlog in a temporary directory with pymavlink's encoder (the message mix of an
autopilot streaming HIGHRES_IMU 50 Hz, ATTITUDE_QUATERNION 20 Hz, GPS_RAW_INT 5 Hz,
SYSTEM_TIME and HEARTBEAT 1 Hz), replays it through the driver and, as a baseline,
through pymavlink's parser alone. Writes benchmarks/results/drivers_mavlink.{json,md}.

Usage: .venv/bin/python benchmarks/drivers_mavlink.py [--seconds 120] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import struct
import tempfile
import time
from pathlib import Path

import _paths  # noqa: F401  (before any project import: see _paths.py)
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from drivers.autopilot import Autopilot

RESULTS = Path(__file__).resolve().parent / "results"
RATES = {"HIGHRES_IMU": 50, "ATTITUDE_QUATERNION": 20, "GPS_RAW_INT": 5, "SYSTEM_TIME": 1,
         "HEARTBEAT": 1}  # fmt: skip


def build_tlog(path: Path, seconds: int) -> int:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    events = sorted((k / hz, name) for name, hz in RATES.items() for k in range(int(seconds * hz)))
    with path.open("wb") as out:
        for t, name in events:
            boot_us = int(t * 1e6)
            if name == "HIGHRES_IMU":
                msg = mav.highres_imu_encode(boot_us, 0.1, 0.0, -9.8, 0.01, 0, 0, 0.2, 0, 0.45,
                                             1013.0, 0, 0, 25, 0x1FFF)  # fmt: skip
            elif name == "ATTITUDE_QUATERNION":
                msg = mav.attitude_quaternion_encode(boot_us // 1000, 0.96, 0, 0, 0.26, 0, 0, 0)
            elif name == "GPS_RAW_INT":
                msg = mav.gps_raw_int_encode(boot_us, 3, 473977000, 85456000, 488000, 80, 150,
                                             0, 0, 12, 488000, 800, 1500, 0, 0, 0)  # fmt: skip
            elif name == "SYSTEM_TIME":
                msg = mav.system_time_encode(1_700_000_000_000_000 + boot_us, boot_us // 1000)
            else:
                msg = mav.heartbeat_encode(10, 3, 0, 0, 4)
            frame = msg.pack(mav)
            mav.seq = (mav.seq + 1) % 256
            out.write(struct.pack(">Q", int((100.0 + t) * 1e6)) + frame)
    return len(events)


def time_driver(path: Path) -> tuple[float, int]:
    start = time.perf_counter()
    with Autopilot(str(path), clock=None) as link:
        decoded = 0
        while link.recv() is not None:
            decoded += 1
    return time.perf_counter() - start, decoded


def time_raw_replay(path: Path) -> tuple[float, int]:
    """The live parse path: each tlog frame as one recorded link chunk (drivers.raw)."""
    data, frames, offset = path.read_bytes(), [], 0
    while offset < len(data):
        stamp_us = struct.unpack_from(">Q", data, offset)[0]
        length = data[offset + 9] + 12
        frames.append(("mavlink", stamp_us * 1e-6, data[offset + 8 : offset + 8 + length]))
        offset += 8 + length
    start = time.perf_counter()
    with Autopilot.from_recording(frames) as link:
        decoded = sum(1 for _ in iter(link.recv, None))
    return time.perf_counter() - start, decoded


def time_pymavlink(path: Path) -> float:
    data = path.read_bytes()
    parser = mavlink2.MAVLink(None)
    start = time.perf_counter()
    offset = 0
    while offset < len(data):
        length = data[offset + 9] + 12  # 8-byte stamp, then v2 header byte 1 = len
        parser.parse_char(data[offset + 8 : offset + 8 + length])
        offset += 8 + length
    return time.perf_counter() - start


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def measure(seconds: int = 120, repeats: int = 3) -> dict[str, object]:
    """Messages/s of the driver and of bare pymavlink (also used by benchmarks/drivers.py)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.tlog"
        n = build_tlog(path, seconds)
        driver = [time_driver(path) for _ in range(repeats)]
        baseline = [time_pymavlink(path) for _ in range(repeats)]
        raw = [time_raw_replay(path) for _ in range(repeats)]
    return {
        "messages": n,
        "decoded_values": driver[0][1],
        "driver_msgs_per_s": n / min(t for t, _ in driver),
        "driver_runs_s": [t for t, _ in driver],
        "pymavlink_parse_only_msgs_per_s": n / min(baseline),
        "raw_replay_msgs_per_s": n / min(t for t, _ in raw),
        "raw_replay_decoded_values": raw[0][1],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=int, default=120)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    result = {
        "benchmark": "drivers_mavlink",
        **measure(args.seconds, args.repeats),
        "machine": {
            "cpu": cpu_model(),
            "cores": os.cpu_count(),
            "python": platform.python_version(),
            "platform": platform.platform(),
            "load_avg_1m": os.getloadavg()[0],
        },
    }
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "drivers_mavlink.json").write_text(json.dumps(result, indent=2) + "\n")
    m, n = result["machine"], result["messages"]
    table = "\n".join([
        "# MAVLink driver throughput (tlog replay)", "",
        f"Machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, "
        f"load {m['load_avg_1m']:.2f}", "",
        f"| path | messages | msgs/s (best of {args.repeats}) |", "|---|---|---|",
        f"| Autopilot.recv (parse + decode + stamp) | {n} | {result['driver_msgs_per_s']:.0f} |",
        f"| Autopilot raw replay (chunk parse, live path) | {n} | "
        f"{result['raw_replay_msgs_per_s']:.0f} |",
        f"| pymavlink parse_char only | {n} | {result['pymavlink_parse_only_msgs_per_s']:.0f} |",
        "",
    ])  # fmt: skip
    (RESULTS / "drivers_mavlink.md").write_text(table)
    print(table)


if __name__ == "__main__":
    main()
