"""Closed loop through the emulated hardware: the base driver commands velocity over
CAN (python-can-remote), the Lynx emulator turns the demands into wheel speeds, the
world moves the robot, and the drivers' wheel odometry and GPS agree with the
world's truth within the modelled differences and noise."""

from __future__ import annotations

import math

import numpy as np

from drivers.autopilot import Autopilot
from drivers.husky_base import HuskyBase
from estimation.types import GpsFix, WheelOdometry
from sim_hw.runner import Runner
from sim_hw.scenario import NOMINAL_WHEEL_RADIUS_M, parse_scenario

TRUE_RADIUS, SLIP, GPS_STD = 0.1640, 0.02, 0.3

SCENARIO = {
    "name": "closed-loop",
    "seed": 3,
    "duration_s": 600,
    "speed": 2.0,
    "robots": [{
        "id": "husky1",
        "start": {"x": 1.0, "y": -2.0, "yaw": 0.5},
        "devices": {
            "base": {"true_wheel_radius_m": TRUE_RADIUS, "slip": SLIP},
            "autopilot": {"gps": {"horizontal_std_m": GPS_STD, "vertical_std_m": 0.5}},
            "detector": None,
        },
    }],
}  # fmt: skip


def _enu(fix: GpsFix, lat0: float, lon0: float) -> np.ndarray:
    r = 6378137.0
    north = math.radians(fix.latitude_deg - lat0) * r
    east = math.radians(fix.longitude_deg - lon0) * r * math.cos(math.radians(lat0))
    return np.array([east, north])


def test_cmd_vel_moves_the_robot_and_odometry_and_gps_agree_with_truth() -> None:
    runner = Runner(parse_scenario(SCENARIO))
    world = runner.world
    endpoints = {e.device: e.url for e in runner.start()}
    try:
        with HuskyBase(endpoints["base"], world.now) as base, \
                Autopilot(endpoints["autopilot"], world.now) as autopilot:  # fmt: skip
            autopilot.wait_heartbeat(timeout=5.0)
            autopilot.request_message_rates({"GPS_RAW_INT": 5.0})
            # the reference: one odometry sample and the truth while still at rest
            # (taking them apart, under load, would count motion as an odometry error)
            odometry: list[WheelOdometry] = []
            while not odometry:
                if isinstance(value := base.recv(0.1), WheelOdometry):
                    odometry.append(value)
            start = world.robot_truth("husky1")
            t_end = world.now() + 6.0
            while world.now() < t_end:
                base.command_velocity(0.5, 0.2)
                if isinstance(value := base.recv(0.02), WheelOdometry):
                    odometry.append(value)
            base.stop()
            health = base.health()
            t_settle = world.now() + 1.0
            while world.now() < t_settle:
                if isinstance(value := base.recv(0.02), WheelOdometry):
                    odometry.append(value)
            while autopilot.recv(0.0) is not None:  # drop fixes taken while moving
                pass
            truth = world.robot_truth("husky1")  # stopped: truth stays put from here
            fixes: list[GpsFix] = []
            while len(fixes) < 10:
                value = autopilot.recv(5.0)
                assert value is not None, "no GPS fix from the autopilot"
                if isinstance(value, GpsFix):
                    fixes.append(value)
    finally:
        runner.close()
    assert runner.error is None

    # the robot moved only because the demands reached the motors
    travelled = np.linalg.norm(truth.position[:2] - start.position[:2])
    assert travelled > 1.5
    yaw_change = math.remainder(truth.yaw - start.yaw, math.tau)
    assert abs(yaw_change) > 0.5

    # odometry (nominal radius) vs truth: the true radius and the slip differ by design
    last = odometry[-1]
    odo_arc = (last.left_travel_m + last.right_travel_m) / 2 - (
        odometry[0].left_travel_m + odometry[0].right_travel_m
    ) / 2
    true_arc_per_odo = TRUE_RADIUS / NOMINAL_WHEEL_RADIUS_M * (1 - SLIP)
    # the chord of the driven arc is shorter than the arc: compare yaw-corrected
    chord_over_arc = math.sin(yaw_change / 2) / (yaw_change / 2)
    predicted_chord = odo_arc * true_arc_per_odo * chord_over_arc
    # (a 1.1 % radius error alone would exceed this bound)
    resets = {j: health.joint(j).power_resets for j in (101, 102, 103, 104)}
    assert abs(travelled - predicted_chord) < 0.004 * travelled + 0.005, (
        f"odometry chord {predicted_chord:.4f} m vs truth {travelled:.4f} m; "
        f"power resets seen {resets}, rejected {dict(health.rejected)}"
    )
    assert abs(last.v) < 0.05 and abs(last.omega) < 0.05  # stopped

    # GPS: mean of 10 fixes of the stopped robot vs truth (datum = world origin)
    datum = world.datum
    gps = np.mean([_enu(f, datum.latitude_deg, datum.longitude_deg) for f in fixes], axis=0)
    assert np.linalg.norm(gps - truth.position[:2]) < 4 * GPS_STD / math.sqrt(10) + 0.05
