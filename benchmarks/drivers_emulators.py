"""Emulator capacity: CPU each device twin needs at its real rate (DESIGN.md section 5).

Each twin is stepped on sim time paced to wall time (as ``sim_hw`` runs it) for a few
seconds, sending to loopback sinks nobody reads (the kernel drops what overflows), and
its CPU use is ``process_time`` over wall time (one thread; nothing else runs in the
process). Also the unpaced CPU per simulated second (the same fraction without the
sleeping).

- VLP-16: the real ``World`` of the default scenario (hall: walls, boxes, cylinders,
  ground; two robots driving), 754 data packets/s plus 1 position packet/s, stepped
  every 10 ms; the issue's goal is well under half a core.
- Autopilot: HEARTBEAT 1 Hz, HIGHRES_IMU 100 Hz, ATTITUDE_QUATERNION 50 Hz,
  GPS_RAW_INT 5 Hz, SYSTEM_TIME 1 Hz over UDP, stepped every 5 ms.
- Lynx: four controllers, feedback 50 Hz and status 20 Hz on a python-can virtual bus,
  stepped every 5 ms.

Used by benchmarks/drivers.py (the one script that writes the driver results).
"""

from __future__ import annotations

import socket
import time
import uuid
from collections.abc import Callable

import _paths  # noqa: F401  (before any project import: see _paths.py)
import can

from sim_hw.autopilot_emulator import AutopilotEmulator
from sim_hw.lynx_emulator import LynxEmulator
from sim_hw.scenario import load_scenario
from sim_hw.vlp16_emulator import Vlp16Config, Vlp16Emulator
from sim_hw.world import World

AUTOPILOT_RATES = {"HIGHRES_IMU": 100.0, "ATTITUDE_QUATERNION": 50.0, "GPS_RAW_INT": 5.0,
                   "SYSTEM_TIME": 1.0, "HEARTBEAT": 1.0}  # fmt: skip


def _driving_world() -> World:
    world = World.from_scenario(load_scenario())
    for rid in world.robot_ids():
        world.set_wheel_speeds(rid, 3.0, 4.0)
    return world


def paced(step: Callable[[float], None], seconds: float, dt: float) -> dict[str, float]:
    """Run ``step(sim_t)`` every ``dt`` of wall time for ``seconds``; CPU fraction used."""
    start_wall, start_cpu = time.perf_counter(), time.process_time()
    k = 0
    while (elapsed := time.perf_counter() - start_wall) < seconds:
        k += 1
        step(k * dt)
        pause = k * dt - (time.perf_counter() - start_wall)
        if pause > 0:
            time.sleep(pause)
    wall, cpu = time.perf_counter() - start_wall, time.process_time() - start_cpu
    return {"cpu_fraction": cpu / wall, "wall_s": wall, "sim_s": k * dt, "lag_s": elapsed - k * dt}


def unpaced(step: Callable[[float], None], sim_seconds: float, dt: float, t0: float) -> float:
    """CPU seconds per simulated second, stepping as fast as possible from ``t0``."""
    start = time.process_time()
    n = round(sim_seconds / dt)
    for k in range(1, n + 1):
        step(t0 + k * dt)
    return (time.process_time() - start) / sim_seconds


def vlp16(seconds: float) -> dict[str, float]:
    world = _driving_world()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sink:
        sink.bind(("127.0.0.1", 0))
        cfg = Vlp16Config(world.robot_ids()[0], sink.getsockname(), sink.getsockname())
        emulator = Vlp16Emulator(world, cfg)

        def step(t: float) -> None:
            world.step(t)
            emulator.step(t)

        try:
            result = paced(step, seconds, 0.01)
            result["packets_per_s"] = emulator.counts.packets / result["sim_s"]
            result["cpu_per_sim_s"] = unpaced(step, seconds, 0.01, result["sim_s"])
        finally:
            emulator.close()
    return result


def autopilot(seconds: float) -> dict[str, float]:
    world = _driving_world()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sink:
        sink.bind(("127.0.0.1", 0))
        emulator = AutopilotEmulator(world, world.robot_ids()[0], udp_port=sink.getsockname()[1])
        try:
            for name, hz in AUTOPILOT_RATES.items():
                emulator.set_rate(name, hz, 0.0)

            def step(t: float) -> None:
                world.step(t)
                emulator.step(t)

            result = paced(step, seconds, 0.005)
            result["messages_per_s"] = emulator.counts["sent"] / result["sim_s"]
            result["cpu_per_sim_s"] = unpaced(step, seconds, 0.005, result["sim_s"])
        finally:
            emulator.close()
    return result


def lynx(seconds: float) -> dict[str, float]:
    world = _driving_world()
    emulator = LynxEmulator(
        world,
        world.robot_ids()[0],
        can.Bus(interface="virtual", channel=f"bench-{uuid.uuid4().hex}"),
    )
    try:

        def step(t: float) -> None:
            world.step(t)
            emulator.step(t)

        result = paced(step, seconds, 0.005)
        sent = emulator.counters["feedback_sent"] + emulator.counters["status_sent"]
        result["frames_per_s"] = sent / result["sim_s"]
        result["cpu_per_sim_s"] = unpaced(step, seconds, 0.005, result["sim_s"])
    finally:
        emulator.close()
    return result


def measure(seconds: float = 3.0) -> dict[str, dict[str, float]]:
    """All three twins, ``seconds`` of wall time each (plus as much sim time unpaced)."""
    return {"vlp16": vlp16(seconds), "autopilot": autopilot(seconds), "lynx": lynx(seconds)}
