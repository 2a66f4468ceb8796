"""Lidar-inertial engine on degraded input: sparse scans, IMU gaps, junk, GPS, wheels."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from lio_runs import TRAJ, config_for, planar_truth, stream
from synthetic_lidar import truth_pose

from estimation.geodesy import LocalTangentPlane
from estimation.slam.lidar_inertial import LidarInertialEngine
from estimation.types import LIDAR_POINT_DTYPE, GpsFix, ImuSample, LidarScan, WheelOdometry

DATUM = LocalTangentPlane(48.1, 11.5, 520.0)


def _final_error(eng: LidarInertialEngine, t: float) -> float:
    return float(np.linalg.norm(eng.pose(t).position[:2] - truth_pose(TRAJ, t)[0][:2]))


def test_sparse_scans_imu_gap_and_junk_are_counted_not_raised() -> None:
    eng = LidarInertialEngine(config_for(3, perturb=False))
    gap = (1.2, 1.6)
    for m in stream(2.5, 3):
        if isinstance(m, ImuSample) and gap[0] < m.stamp < gap[1]:
            continue  # IMU outage
        if isinstance(m, LidarScan) and abs(m.stamp - 0.6) < 1e-9:
            m = LidarScan(m.stamp, m.points[:50])  # nearly empty scan
        assert isinstance(eng.ingest(m), bool)
    nan = np.full(3, np.nan)
    assert not eng.ingest(ImuSample(2.7, nan, nan))
    assert not eng.ingest(ImuSample(0.1, np.zeros(3), np.zeros(3)))  # out of order
    bad = np.zeros(10, dtype=LIDAR_POINT_DTYPE)
    bad["x"] = np.nan
    assert not eng.ingest(LidarScan(2.65, bad))
    assert not eng.ingest("not a measurement")
    h = eng.health()
    assert h["scans_few_points"] == 2
    assert h["imu_rejected"] == 2
    assert h["imu_degraded_edges"] >= 1
    assert _final_error(eng, 2.4) < 0.05  # lidar carries the robot through the gap
    pf = eng.pose_marginal([1.4])  # a node inside the gap: constant-velocity fill
    assert np.all(np.isfinite(pf.information)) and np.linalg.eigvalsh(pf.information).min() > 0


def test_no_imu_at_all_never_starts_and_never_raises() -> None:
    eng = LidarInertialEngine(config_for(0))
    for m in stream(0.5, 0):
        if isinstance(m, LidarScan):
            assert eng.ingest(m) is False
    assert eng.health()["lidar"] == "waiting for imu" and eng.health()["nodes"] == 0


def _gps(t: float, enu_xy: np.ndarray, sigma: float) -> GpsFix:
    lat, lon, alt = DATUM.to_geodetic(np.array([enu_xy[0], enu_xy[1], 0.6]))
    return GpsFix(t, float(lat), float(lon), float(alt), np.diag([sigma**2, sigma**2, 4.0]))


def test_gps_corrects_a_wrong_start_and_the_gate_drops_an_outlier() -> None:
    offset = np.array([2.0, -1.5])
    p0, _ = truth_pose(TRAJ, 0.0)
    # start_gps_wait 0: the engine starts at the first scan, before any fix, from the
    # configured position (start_position.py would otherwise wait for the 0.5 s fix)
    cfg = config_for(
        4, perturb=False, datum=DATUM, initial_position_sigma=5.0, gps_min_interval=0.4,
        start_gps_wait=0.0,
    )

    cfg = replace(cfg, initial_position=(p0[0] + offset[0], p0[1] + offset[1], p0[2]))
    eng = LidarInertialEngine(cfg)
    rng = np.random.default_rng(9)
    fixes = {round(t, 3) for t in np.arange(0.5, 3.0, 0.5)}
    for m in stream(3.0, 4):
        eng.ingest(m)
        if isinstance(m, ImuSample) and round(m.stamp, 3) in fixes:
            truth = truth_pose(TRAJ, m.stamp)[0][:2]
            if round(m.stamp, 3) == 2.0:
                assert not eng.ingest(_gps(m.stamp, truth + np.array([40.0, 0.0]), 0.5))  # outlier
            else:
                assert eng.ingest(_gps(m.stamp, truth + rng.normal(0, 0.5, 2), 0.5))
    bad = _gps(2.9, truth_pose(TRAJ, 2.9)[0][:2], 0.5)
    assert not eng.ingest(
        GpsFix(
            bad.stamp, bad.latitude_deg, bad.longitude_deg, bad.altitude_m, np.full((3, 3), np.nan)
        )
    )
    h = eng.health()
    assert h["gps_used"] == 4 and h["gps_gated_out"] == 1 and h["gps_rejected"] == 1
    err = _final_error(eng, 2.8)
    assert err < 0.8 < np.linalg.norm(offset)  # from 2.5 m off to within the GPS noise
    pf = eng.pose_marginal([2.8])
    sigma = np.sqrt(np.diag(np.linalg.inv(pf.information)))
    assert np.all(sigma < 0.6) and err < 3.0 * sigma.max() + 0.1


def test_wheel_odometry_adds_one_factor_per_edge() -> None:
    eng = LidarInertialEngine(config_for(5, perturb=False))
    for m in stream(2.0, 5):
        if isinstance(m, ImuSample) and round(m.stamp * 200) % 4 == 0:  # 50 Hz wheels
            t = np.array(m.stamp)
            v = float(np.linalg.norm(TRAJ.velocity(t)))
            eng.ingest(WheelOdometry(m.stamp, 0.0, 0.0, v, float(TRAJ.yaw_rate(t))))
        eng.ingest(m)
    k = eng.health()["keyframes"]
    wheel = eng.graph.active_factors - (3 + 3 * (k - 1))
    assert wheel == k - 1  # every keyframe edge is covered by wheel data
    assert eng.graph.graph_factor_count() == eng.graph.active_factors
    err = np.abs(eng.pose_marginal([1.5]).information_vector)  # well-formed
    assert np.all(np.isfinite(err))
    assert (
        np.linalg.norm(
            np.linalg.solve(
                *(lambda f: (f.information, f.information_vector))(eng.pose_marginal([1.5]))
            )
            - planar_truth([1.5])
        )
        < 0.01
    )
