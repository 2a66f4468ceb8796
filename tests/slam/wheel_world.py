"""A wheel-GPS robot in the emulated world (sim_hw.world.World), as measurements (tests helper).

The robot is driven only through ``set_wheel_speeds``; measurements are taken from
``robot_truth`` with the engine's noise laws (200 Hz gyro, 50 Hz wheels, 10 Hz GPS
with 0.5 m noise), GPS respects the world's scripted outages.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from estimation.geodesy import LocalTangentPlane
from estimation.slam.wheel_gps_motion import WheelNoise
from estimation.types import GpsFix, ImuSample, WheelOdometry
from sim_hw import geometry
from sim_hw import world as world_module

START = (1.0, 2.0, 0.3)
DT = 0.005


def world(outages: Sequence[tuple[float, float]] = (), seed: int = 5) -> world_module.World:
    return world_module.World(
        geometry.Scene(), [world_module.RobotSetup("r1", *START)],
        gps_outages={"r1": list(outages)}, seed=seed,
    )  # fmt: skip


def steps(
    w: world_module.World, duration: float, seed: int = 5
) -> Iterator[tuple[float, list[Any], Any]]:
    """(t, the measurements taken at t, the truth at t) every 5 ms up to ``duration``."""
    ltp = LocalTangentPlane.from_datum(w.datum)
    noise = WheelNoise()
    rng = np.random.default_rng(seed)
    travel = 0.0
    for i in range(1, round(duration / DT) + 1):
        t = i * DT
        w.set_wheel_speeds("r1", 4.0 + math.sin(0.3 * t), 4.0 + math.cos(0.2 * t))
        w.step(t)
        truth = w.robot_truth("r1")
        rate = truth.angular_velocity_body[2] + rng.normal(0, noise.gyro_density / math.sqrt(DT))
        out: list[Any] = [ImuSample(t, np.array([0.0, 0.0, rate]), truth.specific_force_body)]
        travel += float(np.linalg.norm(truth.velocity[:2])) * DT
        if i % 4 == 0:
            ds = float(np.linalg.norm(truth.velocity[:2])) * 4 * DT
            meas = travel + rng.normal(0, math.sqrt(noise.k_ds**2 * ds + 1e-6))
            out.append(WheelOdometry(t, meas, meas, ds / (4 * DT), truth.yaw_rate))
        if i % 20 == 0 and w.gps_available("r1"):
            e, n = truth.position[:2] + rng.normal(0, 0.5, 2)
            lat, lon, alt = ltp.to_geodetic(np.array([e, n, 0.0]))
            out.append(GpsFix(t, float(lat), float(lon), float(alt), np.diag([0.25, 0.25, 1])))
        yield t, out, truth
