"""A small duck-typed ``WorldView`` for the CAN tests: one robot integrating a unicycle.

Written apart from ``drivers.kinematics`` (its own constants and formula) so that the
driver's odometry is checked against an independent ground truth.
"""

from __future__ import annotations

import math
import threading

import numpy as np

from sim_hw.interfaces import GeodeticDatum, RobotTruth

WHEEL_RADIUS = 0.1625
TRACK = 0.562 * 1.75


class UnicycleWorld:
    """Implements ``sim_hw.interfaces.WorldView`` for one robot named ``robot_id``."""

    def __init__(self, robot_id: str = "husky1") -> None:
        self.datum = GeodeticDatum(45.0, -73.0, 30.0)
        self.robot_id = robot_id
        self.t = 0.0
        self.x = self.y = self.yaw = 0.0
        self.distance = 0.0  # path length of the body centre
        self.left_travel = self.right_travel = 0.0  # metres per side
        self.wheels = (0.0, 0.0)
        self._lock = threading.Lock()

    def now(self) -> float:
        return self.t

    def robot_ids(self) -> list[str]:
        return [self.robot_id]

    def set_wheel_speeds(self, robot_id: str, left_rad_s: float, right_rad_s: float) -> None:
        assert robot_id == self.robot_id, robot_id
        with self._lock:
            self.wheels = (left_rad_s, right_rad_s)

    def advance(self, t: float) -> None:
        """Integrate the unicycle from the last time to ``t`` at the current wheel speeds."""
        with self._lock:
            dt = t - self.t
            left, right = (w * WHEEL_RADIUS for w in self.wheels)
            v, omega = 0.5 * (left + right), (right - left) / TRACK
            self.x += v * math.cos(self.yaw + 0.5 * omega * dt) * dt
            self.y += v * math.sin(self.yaw + 0.5 * omega * dt) * dt
            self.yaw += omega * dt
            self.distance += abs(v) * dt
            self.left_travel += left * dt
            self.right_travel += right * dt
            self.t = t

    def robot_truth(self, robot_id: str) -> RobotTruth:
        with self._lock:
            left, right = self.wheels
            v = 0.5 * (left + right) * WHEEL_RADIUS
            omega = (right - left) * WHEEL_RADIUS / TRACK
            return RobotTruth(
                self.t, np.array([self.x, self.y, 0.0]), self.yaw,
                np.array([v * math.cos(self.yaw), v * math.sin(self.yaw), 0.0]), omega,
                np.array([0.0, 0.0, 9.81]), np.array([0.0, 0.0, omega]), self.wheels,
            )

    def raycast(self, origins: np.ndarray, directions: np.ndarray, max_range: float) -> np.ndarray:
        return np.full(len(origins), np.nan)

    def target_states(self) -> dict[str, np.ndarray]:
        return {}

    def gps_available(self, robot_id: str) -> bool:
        return True
