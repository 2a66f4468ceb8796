"""Scan-to-map GICP with a fit-derived covariance (estimation/slam/lidar_registration.py)."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from synthetic_lidar import Trajectory, make_scan

from estimation.slam.lidar_registration import (
    LocalMap,
    RegistrationConfig,
    RegistrationError,
    covariance_from_fit,
    downsample,
)


def _static_cloud(x: float, seed: int, step: float = 0.4) -> np.ndarray:
    traj = Trajectory(x0=x, speed=0.0, amp=0.0)  # a sensor standing still: no skew
    p = make_scan(traj, 0.0, np.random.default_rng(seed), azimuth_step_deg=step).points
    return np.stack([p["x"], p["y"], p["z"]], axis=1).astype(float)


def _pose(x: float, y: float, yaw: float) -> np.ndarray:
    return gtsam.Pose3(gtsam.Rot3.Yaw(yaw), gtsam.Point3(x, y, 0.6)).matrix()


def test_recovers_an_offset_and_reports_a_consistent_covariance() -> None:
    m = LocalMap()
    m.add_keyframe(0, downsample(_static_cloud(-1.0, 0), 0.2))
    m.rebuild({0: _pose(-1.0, 0.0, 0.0)})
    truth = gtsam.Pose3(_pose(-0.3, 0.0, 0.0))
    guess = _pose(-0.2, 0.08, 0.03)
    res = m.register(downsample(_static_cloud(-0.3, 1), 0.2), guess)
    err = gtsam.Pose3.Logmap(truth.between(gtsam.Pose3(res.T_map_body)))
    assert np.abs(err[3:]).max() < 0.01 and np.abs(err[:3]).max() < 0.005
    cov = res.covariance
    assert np.allclose(cov, cov.T) and np.linalg.eigvalsh(cov).min() > 0
    sig = np.sqrt(np.diag(cov))
    assert np.all(sig[3:] < 0.05) and np.all(sig[3:] >= RegistrationConfig().min_translation_sigma)
    assert res.inliers > 0.5 * res.source_points


def test_covariance_scales_with_the_fit_and_the_inflation() -> None:
    H = np.diag([4e4, 4e4, 9e4, 1e4, 1e4, 2e4])
    cfg = RegistrationConfig(min_rotation_sigma=0.0, min_translation_sigma=0.0)
    base = covariance_from_fit(H, error=50.0, inliers=1000, config=cfg)
    worse = covariance_from_fit(H, error=100.0, inliers=1000, config=cfg)
    np.testing.assert_allclose(worse, 2.0 * base)
    s2 = 2 * 50.0 / (3 * 1000 - 6)
    np.testing.assert_allclose(np.diag(base), cfg.inflation * s2 / np.diag(H))
    with pytest.raises(RegistrationError):
        covariance_from_fit(-np.eye(6), 1.0, 100, cfg)


def test_a_corridor_is_uncertain_along_its_axis() -> None:
    rng = np.random.default_rng(5)
    n = 3000
    xs = rng.uniform(-10, 10, n)
    zs = rng.uniform(0, 3, n)
    walls = np.concatenate([np.column_stack([xs, np.full(n, side), zs]) for side in (-1.5, 1.5)])
    floor = np.column_stack([rng.uniform(-10, 10, n), rng.uniform(-1.5, 1.5, n), np.zeros(n)])
    cloud = np.concatenate([walls, floor]) + rng.normal(0, 0.005, (3 * n, 3))
    m = LocalMap()
    m.add_keyframe(0, downsample(cloud, 0.2))
    m.rebuild({0: np.eye(4)})
    res = m.register(downsample(cloud + rng.normal(0, 0.005, cloud.shape), 0.2), np.eye(4))
    sig = np.sqrt(np.diag(res.covariance))
    # GICP plane covariances keep a little in-plane weight, so x is weak, not unobserved
    assert sig[3] > 3.0 * sig[4]


def test_too_few_points_and_no_map_raise_typed_errors() -> None:
    m = LocalMap()
    with pytest.raises(RegistrationError):
        m.register(np.zeros((500, 3)), np.eye(4))
    m.add_keyframe(0, np.random.default_rng(0).normal(size=(20, 3)))
    with pytest.raises(RegistrationError):
        m.rebuild({0: np.eye(4)})
    m.add_keyframe(1, downsample(_static_cloud(0.0, 2), 0.2))
    m.rebuild({0: np.eye(4), 1: _pose(0.0, 0.0, 0.0)})
    with pytest.raises(RegistrationError):
        m.register(np.random.default_rng(1).normal(size=(30, 3)), np.eye(4))
