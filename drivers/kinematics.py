"""Skid-steer kinematics of the Husky A300 (reference/hardware-protocols.md section 2.3).

``wheel_radius 0.1625`` m, ``wheel_separation 0.562`` m with
``wheel_separation_multiplier 1.75`` (the effective track that accounts for
skidding), two wheels per side. Wheel speeds are rad/s, positive driving forward.
"""

from __future__ import annotations

from dataclasses import dataclass

from estimation.types import WheelOdometry


@dataclass(frozen=True, slots=True)
class SkidSteerKinematics:
    """Differential-drive model with an effective (multiplied) wheel separation."""

    wheel_radius: float = 0.1625
    wheel_separation: float = 0.562
    separation_multiplier: float = 1.75
    wheels_per_side: int = 2

    def __post_init__(self) -> None:
        if self.wheel_radius <= 0 or self.wheel_separation <= 0:
            raise ValueError("wheel radius and separation must be positive")
        if self.separation_multiplier <= 0 or self.wheels_per_side < 1:
            raise ValueError("separation multiplier must be positive, wheels per side >= 1")

    @property
    def track(self) -> float:
        """Effective wheel separation (m)."""
        return self.wheel_separation * self.separation_multiplier

    def wheel_speeds(self, v: float, omega: float) -> tuple[float, float]:
        """(left, right) wheel rad/s for body ``v`` (m/s) and ``omega`` (rad/s)."""
        half = 0.5 * self.track * omega
        return (v - half) / self.wheel_radius, (v + half) / self.wheel_radius

    def body_velocity(self, left_rad_s: float, right_rad_s: float) -> tuple[float, float]:
        """(v, omega) of the body for (left, right) wheel rad/s; inverse of ``wheel_speeds``."""
        r = self.wheel_radius
        return 0.5 * r * (left_rad_s + right_rad_s), r * (right_rad_s - left_rad_s) / self.track

    def odometry(
        self,
        stamp: float,
        left_travel_rad: float,
        right_travel_rad: float,
        left_rad_s: float,
        right_rad_s: float,
    ) -> WheelOdometry:
        """``WheelOdometry`` from per-side wheel travel (rad) and speed (rad/s)."""
        v, omega = self.body_velocity(left_rad_s, right_rad_s)
        r = self.wheel_radius
        return WheelOdometry(stamp, left_travel_rad * r, right_travel_rad * r, v, omega)


#: The Husky A300 as configured in Clearpath's A300 control config.
A300 = SkidSteerKinematics()
