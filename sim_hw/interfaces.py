"""What a device emulator may ask of the emulated world.

Device emulators (CAN base, autopilot, lidar, detector) are written against this
protocol, not against the concrete ``World``, so each can be tested with a small
duck-typed world and run unchanged inside ``python -m sim_hw``.

Frames follow REP-103: ENU world, FLU body. Stamps are sim-time seconds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True, slots=True, eq=False)
class RobotTruth:
    """Ground truth of one robot at ``stamp``.

    ``specific_force_body`` is what an ideal accelerometer reads in FLU
    (acceleration minus gravity, so +9.81 on z at rest); ``angular_velocity_body``
    what an ideal gyro reads. ``wheel_speeds`` are the actual (left, right) wheel
    angular speeds in rad/s, positive driving forward.
    """

    stamp: float
    position: np.ndarray
    yaw: float
    velocity: np.ndarray
    yaw_rate: float
    specific_force_body: np.ndarray
    angular_velocity_body: np.ndarray
    wheel_speeds: tuple[float, float]


@dataclass(frozen=True, slots=True)
class GeodeticDatum:
    """WGS-84 origin of the world's ENU frame."""

    latitude_deg: float
    longitude_deg: float
    altitude_m: float


class WorldView(Protocol):
    """The world as a device emulator sees it."""

    datum: GeodeticDatum

    def now(self) -> float:
        """Current sim time in seconds."""
        ...

    def robot_ids(self) -> list[str]: ...

    def robot_truth(self, robot_id: str) -> RobotTruth: ...

    def set_wheel_speeds(self, robot_id: str, left_rad_s: float, right_rad_s: float) -> None:
        """Actual wheel angular speeds produced by the motor controllers' dynamics.

        The world integrates the robot's skid-steer motion from these and nothing
        else: a robot moves only because CAN velocity demands reached its motors.
        """
        ...

    def raycast(self, origins: np.ndarray, directions: np.ndarray, max_range: float) -> np.ndarray:
        """Ranges (m) along unit ``directions`` (N, 3) from ``origins`` (N, 3) in the
        world frame; ``nan`` where nothing is hit within ``max_range``."""
        ...

    def target_states(self) -> dict[str, np.ndarray]:
        """True target states [X, Xdot, Y, Ydot] (paper eq. 8) by target id."""
        ...

    def gps_available(self, robot_id: str) -> bool:
        """False during a scripted GPS outage."""
        ...
