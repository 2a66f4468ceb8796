"""Wheel-GPS engine against truth from the emulated world (sim_hw.world.World).

The robot is driven only through ``set_wheel_speeds``; measurements are taken from
``robot_truth`` with the engine's noise laws, GPS respects the world's scripted outage.
"""

from __future__ import annotations

import math

import numpy as np

from estimation.geodesy import LocalTangentPlane
from estimation.slam.wheel_gps import WheelGpsConfig, WheelGpsEngine
from estimation.slam.wheel_gps_motion import WheelNoise
from estimation.types import GpsFix, ImuSample, WheelOdometry
from sim_hw import geometry
from sim_hw import world as world_module


def test_engine_tracks_a_world_robot_through_a_gps_outage() -> None:
    world = world_module.World(
        geometry.Scene(), [world_module.RobotSetup("r1", 1.0, 2.0, 0.3)],
        gps_outages={"r1": [(6.0, 9.0)]}, seed=5,
    )
    ltp = LocalTangentPlane.from_datum(world.datum)
    noise = WheelNoise()
    engine = WheelGpsEngine(WheelGpsConfig(datum=ltp, initial_pose=(1.0, 2.0, 0.3)))
    rng = np.random.default_rng(5)
    travel, dt, errors, outage_seen = 0.0, 0.005, [], False
    for i in range(1, 2401):
        t = i * dt
        world.set_wheel_speeds("r1", 4.0 + math.sin(0.3 * t), 4.0 + math.cos(0.2 * t))
        world.step(t)
        truth = world.robot_truth("r1")
        rate = truth.angular_velocity_body[2] + rng.normal(0, noise.gyro_density / math.sqrt(dt))
        engine.ingest(ImuSample(t, np.array([0.0, 0.0, rate]), truth.specific_force_body))
        travel += float(np.linalg.norm(truth.velocity[:2])) * dt
        if i % 4 == 0:
            ds = float(np.linalg.norm(truth.velocity[:2])) * 4 * dt
            meas = travel + rng.normal(0, math.sqrt(noise.k_ds**2 * ds + 1e-6))
            engine.ingest(WheelOdometry(t, meas, meas, ds / (4 * dt), truth.yaw_rate))
        if i % 20 == 0 and world.gps_available("r1"):
            e, n = truth.position[:2] + rng.normal(0, 0.5, 2)
            lat, lon, alt = ltp.to_geodetic(np.array([e, n, 0.0]))
            engine.ingest(GpsFix(t, float(lat), float(lon), float(alt), np.diag([0.25, 0.25, 1])))
        if i % 40 == 0 and t > 1.0:
            errors.append(np.linalg.norm(engine.pose(t).position[:2] - truth.position[:2]))
        if 8.5 < t < 8.6:
            outage_seen |= "gps_outage" in str(engine.health()["degradation"])
    health = engine.health()
    assert outage_seen and health["state"] == "ok" and health["errors"] == 0
    assert float(np.sqrt(np.mean(np.square(errors)))) < 0.4
