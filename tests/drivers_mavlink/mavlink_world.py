"""A small duck-typed ``WorldView`` for the autopilot tests, and the emulator process.

Run as a script it paces an ``AutopilotEmulator`` on wall time in its own process,
prints ``{"tcp_port": N}`` once ready and takes fault commands on stdin, one per line:
``garbage N``, ``corrupt N``, ``drop N``, ``heartbeat off|on``, ``gps off|on``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import select
import sys
import time

import numpy as np

from sim_hw.autopilot_emulator import AutopilotEmulator
from sim_hw.interfaces import GeodeticDatum, RobotTruth

DATUM = GeodeticDatum(latitude_deg=47.3977, longitude_deg=8.5456, altitude_m=488.0)
#: Truth of the parked robot: ENU position, yaw (ENU, rad).
POSITION = (12.0, -7.5, 0.3)
YAW = math.radians(30.0)


class ParkedRobotWorld:
    """One robot standing still at ``POSITION`` heading ``YAW``; time set by the caller."""

    datum = DATUM

    def __init__(self) -> None:
        self.t = 0.0
        self.gps_on = True

    def now(self) -> float:
        return self.t

    def robot_ids(self) -> list[str]:
        return ["husky"]

    def robot_truth(self, robot_id: str) -> RobotTruth:
        return RobotTruth(
            stamp=self.t,
            position=np.array(POSITION),
            yaw=YAW,
            velocity=np.zeros(3),
            yaw_rate=0.0,
            specific_force_body=np.array([0.0, 0.0, 9.80665]),
            angular_velocity_body=np.zeros(3),
            wheel_speeds=(0.0, 0.0),
        )

    def set_wheel_speeds(self, robot_id: str, left_rad_s: float, right_rad_s: float) -> None:
        raise AssertionError("the autopilot never drives the wheels")

    def raycast(self, origins: np.ndarray, directions: np.ndarray, max_range: float) -> np.ndarray:
        return np.full(len(origins), np.nan)

    def target_states(self) -> dict[str, np.ndarray]:
        return {}

    def gps_available(self, robot_id: str) -> bool:
        return self.gps_on


def _command(emulator: AutopilotEmulator, world: ParkedRobotWorld, line: str) -> bool:
    words = line.split()
    if not words or words[0] == "quit":
        return False
    name, arg = words[0], words[1] if len(words) > 1 else ""
    if name == "garbage":
        emulator.inject_garbage(int(arg))
    elif name == "corrupt":
        emulator.corrupt_next(int(arg))
    elif name == "drop":
        emulator.drop_next(int(arg))
    elif name == "heartbeat":
        emulator.heartbeat_enabled = arg == "on"
    elif name == "gps":
        world.gps_on = arg == "on"
    return True


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--udp-port", type=int, default=None)
    parser.add_argument("--tcp", action="store_true")
    parser.add_argument("--signing-key", default=None, help="hex")
    parser.add_argument("--unix-epoch", type=float, default=1.7e9)
    parser.add_argument("--refuse-interval", action="store_true")
    args = parser.parse_args()
    world = ParkedRobotWorld()
    emulator = AutopilotEmulator(
        world, "husky", udp_port=args.udp_port, tcp_port=0 if args.tcp else None, seed=7,
        signing_key=bytes.fromhex(args.signing_key) if args.signing_key else None,
        unix_epoch_s=args.unix_epoch, accept_message_interval=not args.refuse_interval,
    )  # fmt: skip
    print(json.dumps({"tcp_port": emulator.tcp_port}), flush=True)
    t0 = time.monotonic()
    running = True
    while running:
        world.t = time.monotonic() - t0
        emulator.step(world.t)
        wait = max(0.0, min(emulator.next_due() - (time.monotonic() - t0), 0.01))
        ready, _, _ = select.select([sys.stdin], [], [], wait)
        if ready:  # read the fd itself: a buffered readline would hide queued lines
            chunk = os.read(sys.stdin.fileno(), 4096).decode()
            lines = chunk.splitlines()
            running = bool(chunk) and all(_command(emulator, world, line) for line in lines)
    emulator.close()


if __name__ == "__main__":
    main()
