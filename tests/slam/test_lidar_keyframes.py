"""Keyframes decided on the IMU prediction vs on the registered pose (lidar_scans.py).

The engine registers only the scans whose *predicted* pose crosses a keyframe
threshold. Here every scan of an emulated run (tests/slam/emulated.py) is also
registered the way the engine used to (deskew, refresh the map, GICP from the
prediction: ``KeyframeJobs.probe``) just before the engine ingests it, and the
decision the registered pose would have given is compared with the engine's.

Measured on seeds 1-6 (8 s, 78 scans after the first keyframe each;
``cd tests/slam && python test_lidar_keyframes.py``): with the default thresholds
(1 m / 0.2 rad / 1 s; at <= 0.8 m/s mostly the interval decides) the decisions differ
on 0 of 468 scans; with ``keyframe_interval`` 5 s (distance and angle decide) on 1 of
468. The predicted pose is within 8-11 cm / 6 mrad of the registered one during the
first 2 s (velocity and biases still converging from the start prior) and within
~2 cm afterwards.
"""

from __future__ import annotations

import sys
from dataclasses import replace

import gtsam
import numpy as np
import pytest
from emulated import emulate, lidar_engine, lio_config

from estimation.slam.deskew import Sweep
from estimation.slam.lidar_inertial import LidarInertialEngine
from estimation.slam.lidar_registration import RegistrationError
from estimation.slam.lidar_scans import keyframe_due, scan_points
from estimation.types import LidarScan

DURATION = 8.0


def _registered_pose(engine: LidarInertialEngine, scan: LidarScan) -> gtsam.Pose3 | None:
    """What the engine's former path registered for ``scan`` (``None`` if it failed)."""
    states, cfg = engine.states, engine.config
    stamp = float(scan.stamp)
    nav, bias = states.predict(stamp)
    pts = scan_points(scan, np.asarray(cfg.T_body_lidar, dtype=float), cfg)
    st, gyro = states.imu.gyro_between(stamp, stamp + float(pts[:, 3].max()))
    sweep = Sweep(stamp, pts, st, gyro - bias.gyroscope())
    assert engine._last_keyframe is not None
    try:
        reg = engine._keyframes.probe(nav, sweep, engine._last_keyframe)
        return gtsam.Pose3(reg.T_map_body)
    except RegistrationError:
        return None


def compare_decisions(seed: int, interval: float = 1.0) -> tuple[int, int, float, float]:
    """(scans compared, decisions that differ, max position and angle gap) on one run
    with ``keyframe_interval = interval``."""
    run = emulate(seed, DURATION, ("husky1", "husky2"), ("husky1",))
    engine = LidarInertialEngine(replace(lio_config(run, "husky1"), keyframe_interval=interval))
    compared = differ = 0
    gap_m = gap_rad = 0.0
    for m in run.robots["husky1"].measurements:
        last = engine._last_keyframe
        if isinstance(m, LidarScan) and last is not None and m.stamp > last.stamp:
            kf = engine.states.value("x", last.index)
            predicted = engine.states.predict(float(m.stamp))[0].pose()
            registered = _registered_pose(engine, m)
            if registered is not None:
                elapsed = float(m.stamp) - last.stamp
                compared += 1
                differ += int(keyframe_due(kf, predicted, elapsed, engine.config)
                              != keyframe_due(kf, registered, elapsed, engine.config))
                d = predicted.between(registered)
                gap_m = max(gap_m, float(np.linalg.norm(d.translation())))
                gap_rad = max(gap_rad, float(np.linalg.norm(gtsam.Rot3.Logmap(d.rotation()))))
        engine.ingest(m)
    return compared, differ, gap_m, gap_rad


@pytest.mark.parametrize("interval", [1.0, 5.0])
def test_prediction_and_registration_agree_on_keyframes(interval: float) -> None:
    compared, differ, gap_m, gap_rad = compare_decisions(1, interval)
    assert compared > 60
    assert differ <= 0.05 * compared, (differ, compared)
    assert gap_m < 0.15 and gap_rad < 0.01, (gap_m, gap_rad)


def test_only_keyframe_scans_are_registered() -> None:
    run = emulate(1, DURATION, ("husky1", "husky2"), ("husky1",))
    engine = lidar_engine(run, "husky1")
    h = engine.health()
    scans = len(run.robots["husky1"].of_type(LidarScan))
    assert h["scans"] == scans
    assert h["keyframes"] + h["scans_skipped"] + h["registration_failures"] == scans
    assert 5 <= h["keyframes"] <= 0.2 * scans  # ~1 per second at 10 Hz
    assert h["scans_few_points"] == 0 and h["scans_out_of_order"] == 0


if __name__ == "__main__":
    for interval in (1.0, 5.0):
        total, worst = [0, 0], [0.0, 0.0]
        for s in range(1, 7):
            c, d, gm, gr = compare_decisions(s, interval)
            total = [total[0] + c, total[1] + d]
            worst = [max(worst[0], gm), max(worst[1], gr)]
            print(f"interval {interval} s, seed {s}: {d} of {c} differ; "
                  f"gap {gm:.4f} m, {gr:.5f} rad")
        print(f"interval {interval} s: {total[1]} of {total[0]} differ; largest gap "
              f"{worst[0]:.4f} m, {worst[1]:.5f} rad")
    sys.exit(0)
