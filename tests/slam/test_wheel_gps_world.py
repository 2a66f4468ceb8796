"""Wheel-GPS engine against truth from the emulated world (sim_hw.world.World).

The robot is driven only through ``set_wheel_speeds``; measurements are taken from
``robot_truth`` with the engine's noise laws, GPS respects the world's scripted outage
(tests/slam/wheel_world.py).
"""

from __future__ import annotations

import numpy as np
from wheel_world import START, steps, world

from estimation.geodesy import LocalTangentPlane
from estimation.slam.wheel_gps import WheelGpsConfig, WheelGpsEngine


def test_engine_tracks_a_world_robot_through_a_gps_outage() -> None:
    w = world(outages=[(6.0, 9.0)])
    ltp = LocalTangentPlane.from_datum(w.datum)
    engine = WheelGpsEngine(WheelGpsConfig(datum=ltp, initial_pose=START))
    errors, outage_seen = [], False
    for i, (t, measurements, truth) in enumerate(steps(w, 12.0), start=1):
        for m in measurements:
            engine.ingest(m)
        if i % 40 == 0 and t > 1.0:
            errors.append(np.linalg.norm(engine.pose(t).position[:2] - truth.position[:2]))
        if 8.5 < t < 8.6:
            outage_seen |= "gps_outage" in str(engine.health()["degradation"])
    health = engine.health()
    assert outage_seen and health["state"] == "ok" and health["errors"] == 0
    assert float(np.sqrt(np.mean(np.square(errors)))) < 0.4
