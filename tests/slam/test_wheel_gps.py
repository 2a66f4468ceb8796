"""Wheel-GPS engine on synthetic streams with known noise: accuracy, consistency, faults.

Documented bounds (σ_gps = 0.5 m at 10 Hz, noise of ``WheelNoise()``): trajectory
RMS error (ATE) < 0.25 m with GPS, < 1.5 m at the end of a 6 s GPS outage; NEES of
the position marginals over 30 seeds inside the two-sided 99 % chi-square interval.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.stats
from synthetic import DATUM, make_run

from estimation.slam.base import SlamError
from estimation.slam.wheel_gps import WheelGpsConfig, WheelGpsEngine
from estimation.types import LIDAR_POINT_DTYPE, GpsFix, LidarScan, WheelOdometry

SEEDS = range(30)


def _engine(run, **overrides) -> WheelGpsEngine:
    cfg = {"datum": DATUM, "initial_pose": run.initial_pose, **overrides}
    return WheelGpsEngine(WheelGpsConfig(**cfg))


def _feed(engine: WheelGpsEngine, measurements) -> None:
    for m in measurements:
        engine.ingest(m)


def _nees(engine: WheelGpsEngine, run, stamps) -> float:
    f = engine.pose_marginal(stamps)
    mean = np.linalg.solve(f.information, f.information_vector)
    err = np.concatenate([run.truth_at(t)[:2] for t in stamps]) - mean
    return float(err @ f.information @ err)


def _ate(engine: WheelGpsEngine, run) -> float:
    err = [np.linalg.norm(p.position[:2] - run.truth_at(p.stamp)[:2])
           for p in engine.trajectory()]
    return float(np.sqrt(np.mean(np.square(err))))


def _inside_chi2(total: float, dof: int) -> bool:
    lo, hi = scipy.stats.chi2.ppf([0.005, 0.995], dof)
    return bool(lo <= total <= hi)


def test_nees_of_joint_marginals_over_seeds_is_inside_the_chi2_bound() -> None:
    single, joint, ates = [], [], []
    for seed in SEEDS:
        run = make_run(seed, duration=8.0)
        engine = _engine(run)
        _feed(engine, run.measurements)
        single.append(_nees(engine, run, [5.517]))          # between nodes: a split
        joint.append(_nees(engine, run, [7.95, 2.211]))     # joint over two stamps
        ates.append(_ate(engine, run))
        assert engine.health()["errors"] == 0
    assert _inside_chi2(sum(single), 2 * len(SEEDS)), np.mean(single)
    assert _inside_chi2(sum(joint), 4 * len(SEEDS)), np.mean(joint)
    assert max(ates) < 0.25


def test_gps_outage_is_reported_and_dead_reckoning_stays_consistent() -> None:
    nees, end_errors = [], []
    for seed in range(20):
        run = make_run(seed, duration=10.0, gps_outage=(3.0, 9.0))
        engine = _engine(run)
        during = [m for m in run.measurements if m.stamp < 8.9]
        _feed(engine, during)
        health = engine.health()
        assert health["state"] == "degraded" and "gps_outage" in str(health["degradation"])
        nees.append(_nees(engine, run, [8.85]))
        end_errors.append(np.linalg.norm(engine.pose(8.85).position[:2] - run.truth_at(8.85)[:2]))
        _feed(engine, [m for m in run.measurements if m.stamp >= 8.9])
        assert engine.health()["state"] == "ok"
        assert engine.health()["errors"] == 0
    assert _inside_chi2(sum(nees), 2 * len(nees)), np.mean(nees)
    assert max(end_errors) < 1.5


def test_imu_gap_falls_back_to_wheel_heading_and_is_reported() -> None:
    run = make_run(4, duration=10.0, imu_gap=(4.0, 6.0))
    engine = _engine(run)
    _feed(engine, [m for m in run.measurements if m.stamp < 5.0])
    health = engine.health()
    assert "imu_gap" in str(health["degradation"]) and health["wheel_only_steps"] > 0
    _feed(engine, [m for m in run.measurements if m.stamp >= 5.0])
    health = engine.health()
    assert health["state"] == "ok" and health["imu_gaps"] == 1 and health["errors"] == 0
    assert _ate(engine, run) < 0.25


def test_odometry_gap_keeps_distance_from_cumulative_travel() -> None:
    run = make_run(5, duration=10.0, odometry_gap=(4.0, 4.6), gps_outage=(3.0, 7.0))
    engine = _engine(run)
    _feed(engine, run.measurements)
    assert engine.health()["errors"] == 0
    assert _ate(engine, run) < 0.4


def test_factor_count_after_n_updates_counts_each_factor_once() -> None:
    run = make_run(1, duration=6.0)
    engine = _engine(run)
    _feed(engine, run.measurements)
    engine.pose_marginal([3.3337])
    h = engine.health()
    # prior + one motion factor per consecutive node pair + each accepted GPS fix once.
    expected = 1 + (h["nodes"] - 1) + h["gps_accepted"]
    assert h["updates"] > 100
    assert h["factors"] == h["graph_factors"] == expected
    assert h["gps_accepted"] + h["gps_rejected"] == 59 and h["splits"] == 1


def test_outlier_fix_is_gated_and_wrong_start_is_reacquired() -> None:
    run = make_run(2, duration=6.0)
    engine = _engine(run)
    fixes = [m for m in run.measurements if isinstance(m, GpsFix)]
    bad = fixes[30]
    lat, lon, alt = DATUM.to_geodetic(DATUM.to_enu(bad.latitude_deg, bad.longitude_deg,
                                                   bad.altitude_m) + np.array([40.0, 0, 0]))
    outlier = GpsFix(bad.stamp, float(lat), float(lon), float(alt), bad.position_covariance)
    _feed(engine, [outlier if m is bad else m for m in run.measurements])
    assert engine.health()["gps_rejected"] == 1
    assert _ate(engine, run) < 0.25
    x, y, yaw = run.initial_pose
    # No wait for a fix at the start (start_position.py would replace a position 30 m off):
    # the first odometry starts the engine from the configured pose.
    lost = _engine(run, initial_pose=(x + 30.0, y, yaw), start_gps_wait_s=0.0)
    _feed(lost, run.measurements)
    assert lost.health()["start"] == "configured (no gps fix)"
    # A grossly wrong, overconfident start is reported, not repaired (needs a reset).
    health = lost.health()
    assert health["gps_reacquired"] >= 1 and health["errors"] == 0
    assert health["state"] == "degraded" and "gps_rejecting" in str(health["degradation"])


def test_start_without_initial_pose_uses_gps_and_imu_attitude() -> None:
    run = make_run(3, duration=8.0, attitude_sigma=0.03)
    engine = _engine(run, initial_pose=None, use_imu_attitude=True)
    _feed(engine, run.measurements)
    health = engine.health()
    assert health["yaw_factors"] >= 6 and health["errors"] == 0
    est = engine.pose(7.9)
    assert np.linalg.norm(est.position[:2] - run.truth_at(7.9)[:2]) < 0.3
    yaw = 2 * math.atan2(est.orientation_xyzw[2], est.orientation_xyzw[3])
    assert abs(math.remainder(yaw - run.truth_at(7.9)[2], 2 * math.pi)) < 0.05


def test_bad_input_is_counted_and_skipped() -> None:
    run = make_run(6, duration=2.0)
    engine = _engine(run)
    _feed(engine, run.measurements[:200])
    last = run.measurements[199].stamp
    assert not engine.ingest(WheelOdometry(last + 0.01, math.nan, 0.0, 0.0, 0.0))
    assert not engine.ingest(WheelOdometry(0.001, 0.0, 0.0, 0.0, 0.0))  # out of order
    assert not engine.ingest(GpsFix(last + 0.01, 47.0, 8.0, 400.0, np.eye(3), fix_type=0))
    assert not engine.ingest(GpsFix(last + 0.02, 95.0, 8.0, 400.0, np.eye(3)))
    assert not engine.ingest(GpsFix(last + 0.03, 47.0, 8.0, 400.0, -np.eye(3)))
    scan = LidarScan(last, np.zeros(3, dtype=LIDAR_POINT_DTYPE))
    assert not engine.ingest(scan)
    assert not engine.ingest("not a measurement")
    h = engine.health()
    assert (h["invalid"], h["out_of_order"], h["gps_invalid"], h["ignored"]) == (1, 1, 3, 2)
    assert h["errors"] == 0
    with pytest.raises(SlamError):
        engine.pose_marginal([last + 100.0])
