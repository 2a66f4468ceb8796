"""A small duck-typed ``WorldView`` for the VLP-16 tests: one robot in a closed box room.

Ray casting is analytic (ray-plane intersection with the six faces), so the tests
know exactly where every return must lie. Run as a script it is the emulator
process of the contract test: it paces sim time = wall time and sends to the
given ports until its duration is over (or stdin closes).
"""

from __future__ import annotations

import argparse
import select
import sys
import time
from dataclasses import dataclass

import numpy as np

from sim_hw.interfaces import GeodeticDatum, RobotTruth


@dataclass
class RoomWorld:
    """Box room ``[x0, x1] x [y0, y1] x [0, height]``; the robot stands still."""

    x0: float = -5.0
    x1: float = 5.0
    y0: float = -4.0
    y1: float = 4.0
    height: float = 3.0
    robot_xy: tuple[float, float] = (1.0, 0.5)
    robot_yaw: float = 0.3
    gps: bool = True
    t: float = 0.0

    def __post_init__(self) -> None:
        self.datum = GeodeticDatum(48.1173, 11.5167, 520.0)

    def now(self) -> float:
        return self.t

    def robot_ids(self) -> list[str]:
        return ["husky"]

    def robot_truth(self, robot_id: str) -> RobotTruth:
        if robot_id != "husky":
            raise KeyError(robot_id)
        return RobotTruth(
            stamp=self.t, position=np.array([*self.robot_xy, 0.0]), yaw=self.robot_yaw,
            velocity=np.zeros(3), yaw_rate=0.0, specific_force_body=np.array([0, 0, 9.81]),
            angular_velocity_body=np.zeros(3), wheel_speeds=(0.0, 0.0),
        )  # fmt: skip

    def set_wheel_speeds(self, robot_id: str, left_rad_s: float, right_rad_s: float) -> None:
        raise NotImplementedError("the room robot does not drive")

    def target_states(self) -> dict[str, np.ndarray]:
        return {}

    def gps_available(self, robot_id: str) -> bool:
        return self.gps

    def raycast(self, origins: np.ndarray, directions: np.ndarray, max_range: float) -> np.ndarray:
        lo = np.array([self.x0, self.y0, 0.0])
        hi = np.array([self.x1, self.y1, self.height])
        with np.errstate(divide="ignore", invalid="ignore"):
            t_lo = (lo - origins) / directions
            t_hi = (hi - origins) / directions
        exits = np.where(directions > 0, t_hi, np.where(directions < 0, t_lo, np.inf))
        r = exits.min(axis=1)
        return np.where(r <= max_range, r, np.nan)

    def distance_to_surface(self, points_world: np.ndarray) -> np.ndarray:
        """Distance of each point to the nearest face of the room."""
        p = points_world
        faces = np.stack(
            [p[:, 0] - self.x0, self.x1 - p[:, 0], p[:, 1] - self.y0, self.y1 - p[:, 1],
             p[:, 2], self.height - p[:, 2]], axis=1,
        )  # fmt: skip
        return np.abs(faces).min(axis=1)


def main() -> None:
    from sim_hw.vlp16_emulator import Vlp16Config, Vlp16Emulator

    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("data_port", type=int)
    parser.add_argument("position_port", type=int)
    parser.add_argument("--duration", type=float, default=3.0)
    args = parser.parse_args()
    world = RoomWorld()
    config = Vlp16Config(
        "husky", ("127.0.0.1", args.data_port), ("127.0.0.1", args.position_port),
        mount_xyz=(0.2, 0.0, 0.5), position_rate_hz=5.0,
    )  # fmt: skip
    emulator = Vlp16Emulator(world, config)
    end = time.time() + args.duration
    print("ready", flush=True)
    try:
        while (now := time.time()) < end:
            world.t = now
            emulator.step(now)
            if select.select([sys.stdin], [], [], 0.005)[0] and not sys.stdin.readline():
                break
    finally:
        emulator.close()
    print(f"sent {emulator.counts.packets} {emulator.counts.position_packets}", flush=True)


if __name__ == "__main__":
    main()
