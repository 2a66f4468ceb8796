"""Run the Lynx emulator as its own process for the contract tests.

``python lynx_emulator_proc.py HOST:PORT`` joins the python-can-remote server,
steps a ``UnicycleWorld`` and the emulator at about 200 Hz in (paced) sim time,
and takes commands on stdin, one per line, answering one JSON line each:
``truth``, ``wrong_dlc N``, ``bad_index N``, ``unknown_id N``, ``error_frame CLASS``,
``silence CAN_ID SECONDS``, ``reset CAN_ID``, ``quit``.
"""

from __future__ import annotations

import json
import sys
import threading
import time

from can_test_world import UnicycleWorld

from sim_hw.lynx_emulator import LynxEmulator

STEP_S = 0.005


def run(channel: str) -> None:
    world = UnicycleWorld()
    emulator = LynxEmulator.connect(channel, world, world.robot_id)
    stop = threading.Event()
    t0 = time.monotonic()  # test harness pacing of sim time, as sim_hw/clock.py would

    def loop() -> None:
        while not stop.is_set():
            world.advance(time.monotonic() - t0)
            emulator.step(world.now())
            stop.wait(STEP_S)

    runner = threading.Thread(target=loop, name="emulator-runner")
    runner.start()
    print(json.dumps({"ready": True}), flush=True)
    try:
        for line in sys.stdin:
            words = line.split()
            if not words:
                continue
            if words[0] == "quit":
                break
            print(json.dumps(handle(words, world, emulator)), flush=True)
    finally:
        stop.set()
        runner.join()
        emulator.close()


def handle(words: list[str], world: UnicycleWorld, emulator: LynxEmulator) -> dict[str, object]:
    cmd, args = words[0], [float(a) for a in words[1:]]
    if cmd == "truth":
        return {
            "t": world.t, "distance": world.distance, "yaw": world.yaw,
            "left_travel": world.left_travel, "right_travel": world.right_travel,
            "wheels": list(world.wheels), "counters": dict(emulator.counters),
            "demands": {cid: m.demand for cid, m in emulator.motors.items()},
        }
    count = int(args[0]) if args else 1
    if cmd == "wrong_dlc":
        for _ in range(count):
            emulator.inject_wrong_dlc()
    elif cmd == "bad_index":
        for _ in range(count):
            emulator.inject_bad_index()
    elif cmd == "unknown_id":
        for _ in range(count):
            emulator.inject_unknown_id()
    elif cmd == "error_frame":
        emulator.inject_error_frame(int(args[0]))
    elif cmd == "silence":
        emulator.silence(int(args[0]), args[1], world.now())
    elif cmd == "reset":
        emulator.power_reset(int(args[0]))
    else:
        return {"ok": False, "error": f"unknown command {cmd!r}"}
    return {"ok": True}


if __name__ == "__main__":
    run(sys.argv[1])
