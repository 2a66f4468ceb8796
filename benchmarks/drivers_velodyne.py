"""VLP-16 driver and emulator throughput (hardware-protocols.md §6.2: 754 packets/s).

Measures, on the packets of the emulated room:
- decode throughput of ``decode_packets`` per packet and in batches of a revolution,
- the whole receive path (``parse_packet`` + ``ScanAssembler``) in packets/s,
- the emulator's capacity (ray casting + encoding, packets/s of CPU time) and the
  CPU fraction it needs at the sensor's 754 packets/s.

Writes benchmarks/results/drivers_velodyne.json and .md with a machine description.
Run: .venv/bin/python benchmarks/drivers_velodyne.py
"""

from __future__ import annotations

import json
import socket
import sys
import time
from collections.abc import Callable
from pathlib import Path

import _paths  # noqa: F401  (before any project import: see _paths.py)
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "drivers_velodyne"))  # the room world of the tests

from velodyne_room_world import RoomWorld  # noqa: E402

from drivers.velodyne.assembler import ScanAssembler  # noqa: E402
from drivers.velodyne.codec import decode_packets, parse_packet  # noqa: E402
from field.machine import machine  # noqa: E402
from sim_hw.vlp16_emulator import Vlp16Config, Vlp16Emulator  # noqa: E402

SENSOR_RATE = 754.0


def best_of(repeats: int, run: Callable[[], object]) -> float:
    """Smallest CPU time (s) of ``repeats`` runs."""
    times = []
    for _ in range(repeats):
        t0 = time.process_time()
        run()
        times.append(time.process_time() - t0)
    return min(times)


def emulate(world: RoomWorld, seconds: float, step_s: float = 0.01) -> tuple[list[bytes], float]:
    """Run the emulator over ``seconds`` of sim time, sending real UDP to a loopback sink."""
    sent: list[bytes] = []
    with (
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sink,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx,
    ):
        sink.bind(("127.0.0.1", 0))

        def send(payload: bytes, destination: tuple[str, int]) -> None:
            sent.append(payload)
            tx.sendto(payload, destination)

        config = Vlp16Config("husky", sink.getsockname())
        emulator = Vlp16Emulator(world, config, send=send)
        t0 = time.process_time()
        for i in range(round(seconds / step_s) + 1):
            world.t = 1000.0 + i * step_s
            emulator.step(world.t)
        return sent, time.process_time() - t0


def measure() -> dict[str, float]:
    """Every number of this benchmark (also used by benchmarks/drivers.py)."""
    world = RoomWorld()
    packets, emulate_cpu = emulate(world, 2.0)
    emulator_rate = len(packets) / emulate_cpu
    revolution = packets[:76]
    batch = b"".join(revolution)
    stamps = np.zeros(len(revolution))
    repeats = 20
    batch_cpu = best_of(5, lambda: [decode_packets(batch, stamps) for _ in range(repeats)])
    single_cpu = best_of(
        5, lambda: [decode_packets(p, stamps[:1]) for p in revolution for _ in range(4)]
    )

    def receive_path() -> None:
        assembler = ScanAssembler()
        for packet in packets:
            info = parse_packet(packet)
            assembler.add(packet, info, info.timestamp_us * 1e-6)

    receive_cpu = best_of(3, receive_path)
    results = {
        "decode_batch_packets_per_s": repeats * len(revolution) / batch_cpu,
        "decode_single_packets_per_s": 4 * len(revolution) / single_cpu,
        "receive_path_packets_per_s": len(packets) / receive_cpu,
        "emulator_packets_per_s": emulator_rate,
        "emulator_cpu_fraction_at_754": SENSOR_RATE / emulator_rate,
        "receive_cpu_fraction_at_754": SENSOR_RATE * receive_cpu / len(packets),
        "packets": len(packets),
    }
    return results


def main() -> None:
    results = measure()
    out = {"benchmark": "drivers_velodyne", "machine": machine(), "results": results}
    results_dir = ROOT / "benchmarks" / "results"
    results_dir.mkdir(parents=True, exist_ok=True)
    (results_dir / "drivers_velodyne.json").write_text(json.dumps(out, indent=2) + "\n")
    rows = [
        ("decode, batches of 76 packets", f"{results['decode_batch_packets_per_s']:,.0f} pkt/s"),
        ("decode, one packet per call", f"{results['decode_single_packets_per_s']:,.0f} pkt/s"),
        ("receive path (parse + assemble)", f"{results['receive_path_packets_per_s']:,.0f} pkt/s"),
        ("receive path CPU at 754 pkt/s", f"{100 * results['receive_cpu_fraction_at_754']:.1f} %"),
        ("emulator capacity (raycast+encode)", f"{results['emulator_packets_per_s']:,.0f} pkt/s"),
        ("emulator CPU at 754 pkt/s", f"{100 * results['emulator_cpu_fraction_at_754']:.1f} %"),
    ]
    m = out["machine"]
    md = [
        "# drivers_velodyne benchmark",
        "",
        f"Machine: {m['cpu']}, {m['cores']} cores, load {m['load_avg_1m']}, "
        f"Python {m['python']}, numpy {m['numpy']}, {m['platform']}. "
        "CPU time (process_time), best of several runs; the machine is shared.",
        "",
        "| measure | value |",
        "|---|---|",
        *(f"| {name} | {value} |" for name, value in rows),
        "",
    ]
    (results_dir / "drivers_velodyne.md").write_text("\n".join(md))
    print("\n".join(md))


if __name__ == "__main__":
    main()
