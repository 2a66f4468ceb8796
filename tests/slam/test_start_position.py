"""A robot restarted away from its configured start (estimation/slam/start_position.py).

Emulated run (tests/slam/emulated.py, seed 1, 8 s; GPS sigma 0.5 m on husky1, 0.8 m on
husky2, 10 Hz): each engine is configured with the truth at t = 0 shifted by 10 m, as
a restarted robot would be. It must start from the GPS fix, accept the GPS fixes and
stay with the truth. Measured: position RMS over the trajectory 0.14 m (lidar-inertial)
and 0.18 m (wheel-GPS) against 0.017 / 0.17 m from the right configured start, every
fix accepted. Without a fix at the start (the former behaviour) the 10 m error stays
and the gate refuses the fixes (76 gated out / 79 rejected), which the controls check.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from emulated import emulate, lio_config, perturbed_start

from estimation.slam.base import SlamEngine
from estimation.slam.lidar_inertial import LidarInertialEngine
from estimation.slam.wheel_gps import WheelGpsConfig, WheelGpsEngine
from estimation.types import GpsFix, LidarScan, WheelOdometry

OFFSET = np.array([10.0, 0.0])


def _run():
    return emulate(1, 8.0, ("husky1", "husky2"), ("husky1",))


def _lidar(offset: np.ndarray, **overrides) -> LidarInertialEngine:
    cfg = lio_config(_run(), "husky1")
    x, y, z = cfg.initial_position
    start = (x + float(offset[0]), y + float(offset[1]), z)
    return LidarInertialEngine(replace(cfg, initial_position=start, **overrides))


def _wheel(offset: np.ndarray, yaw_offset: float = 0.0, **overrides) -> WheelGpsEngine:
    run = _run()
    x, y, yaw = perturbed_start(run.robots["husky2"], run.seed, 0.1, 0.05)
    start = (x + float(offset[0]), y + float(offset[1]), yaw + yaw_offset)
    return WheelGpsEngine(WheelGpsConfig(datum=run.datum, initial_pose=start, **overrides))


ENGINES = {"lidar_inertial": (_lidar, "husky1"), "wheel_gps": (_wheel, "husky2")}


def _feed(engine: SlamEngine, robot: str, keep=lambda m: True) -> np.ndarray:
    """Ingest the robot's streams; the position errors at the trajectory nodes."""
    streams = _run().robots[robot]
    for m in streams.measurements:
        if keep(m):
            engine.ingest(m)
    return np.array([np.linalg.norm(p.position[:2] - streams.truth_at(p.stamp)[:2])
                     for p in engine.trajectory()])


def _gps_counts(engine: SlamEngine) -> tuple[int, int]:
    """(fixes used, fixes refused by the gate)."""
    h = engine.health()
    if isinstance(engine, LidarInertialEngine):
        return int(h["gps_used"]), int(h["gps_gated_out"])
    return int(h["gps_accepted"]) + int(h["gps_reacquired"]), int(h["gps_rejected"])


@pytest.mark.parametrize("name", sorted(ENGINES))
def test_restart_10_m_away_starts_from_gps_and_accepts_the_fixes(name: str) -> None:
    make, robot = ENGINES[name]
    engine = make(OFFSET)
    errors = _feed(engine, robot)
    assert str(engine.health()["start"]).startswith("gps (configured position")
    used, refused = _gps_counts(engine)
    assert used >= 8 and refused == 0, engine.health()  # >= one per second for 8 s
    assert np.sqrt(np.mean(errors**2)) < 0.3 and errors[-1] < 0.4, errors


@pytest.mark.parametrize("name", sorted(ENGINES))
def test_right_configured_start_is_kept(name: str) -> None:
    make, robot = ENGINES[name]
    engine = make(np.zeros(2))
    errors = _feed(engine, robot)
    assert engine.health()["start"] == "configured"
    assert errors[0] < 0.3, errors


def test_without_a_fix_at_the_start_the_wrong_start_stays() -> None:
    """Controls: no fix by the first pose (wait 0, early fixes dropped) is the former
    behaviour, 10 m off for good with the gate refusing the fixes."""
    lidar = _lidar(OFFSET, start_gps_wait=0.0)
    errors = _feed(lidar, "husky1", lambda m: not (isinstance(m, GpsFix) and m.stamp < 0.5))
    assert lidar.health()["start"] == "configured (no gps fix)"
    assert _gps_counts(lidar)[1] > 50 and errors.min() > 9.0
    wheel = _wheel(OFFSET, start_gps_wait_s=0.0)  # odometry comes first: no fix yet
    errors = _feed(wheel, "husky2")
    assert wheel.health()["start"] == "configured (no gps fix)"
    assert _gps_counts(wheel)[1] > 50 and errors.min() > 9.0


def test_without_gps_the_configured_pose_is_the_fallback_after_the_wait() -> None:
    no_gps = lambda m: not isinstance(m, GpsFix)  # noqa: E731
    lidar = _lidar(OFFSET)
    _feed(lidar, "husky1", no_gps)
    h = lidar.health()
    scans = [m.stamp for m in _run().robots["husky1"].of_type(LidarScan)]
    waited = next(i for i, s in enumerate(scans) if s - scans[0] >= 1.5)  # start_gps_wait
    assert h["start"] == "configured (no gps fix)" and h["scans_before_gps"] == waited >= 14
    assert lidar.trajectory()[0].stamp == scans[waited]
    wheel = _wheel(OFFSET)
    _feed(wheel, "husky2", no_gps)
    first_odometry = _run().robots["husky2"].of_type(WheelOdometry)[0].stamp
    assert wheel.health()["start"] == "configured (no gps fix)"
    assert wheel.trajectory()[0].stamp == first_odometry


def test_wheel_gps_yaw_is_the_configured_one_unless_it_uses_imu_attitude() -> None:
    """Restarted 10 m away and turned by 0.6 rad: the IMU attitude corrects the yaw; the
    configured yaw, kept without it, costs accuracy (measured RMS 0.60 m vs 0.17 m)."""
    with_attitude = _wheel(OFFSET, 0.6, use_imu_attitude=True)
    errors = _feed(with_attitude, "husky2")
    assert np.sqrt(np.mean(errors**2)) < 0.3
    configured_yaw = _wheel(OFFSET, 0.6)
    errors = _feed(configured_yaw, "husky2")
    assert np.sqrt(np.mean(errors**2)) > 0.4
