"""Deskewing with per-point times (estimation/slam/deskew.py) on a skewed synthetic sweep."""

from __future__ import annotations

import gtsam
import numpy as np
from synthetic_lidar import SWEEP_S, Trajectory, make_scan

from estimation.slam.deskew import SweepMotion, deskew, exp_so3, rotate_by_rotvec


def test_rodrigues_matches_gtsam_expmap() -> None:
    rng = np.random.default_rng(3)
    phi = rng.normal(0.0, 1.0, (50, 3))
    x = rng.normal(0.0, 1.0, (50, 3))
    ours = rotate_by_rotvec(phi, x)
    ref = np.array([gtsam.Rot3.Expmap(p).rotate(v) for p, v in zip(phi, x, strict=True)])
    np.testing.assert_allclose(ours, ref, atol=1e-12)
    np.testing.assert_allclose(exp_so3(phi[0]), gtsam.Rot3.Expmap(phi[0]).matrix(), atol=1e-12)
    tiny = np.full(3, 1e-12)
    np.testing.assert_allclose(rotate_by_rotvec(tiny, x[:1]), x[:1], atol=1e-11)


def _world_points(traj: Trajectory, stamp: float, xyz: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Truth: each point placed with the sensor pose at its own firing time."""
    t = stamp + times
    yaw = traj.yaw(t)
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.empty_like(xyz)
    out[:, 0] = c * xyz[:, 0] - s * xyz[:, 1]
    out[:, 1] = s * xyz[:, 0] + c * xyz[:, 1]
    out[:, 2] = xyz[:, 2]
    return out + traj.position(t)


def test_deskew_with_true_motion_removes_the_sweep_distortion() -> None:
    traj = Trajectory(speed=1.5, amp=1.0, omega=1.2)  # fast turn: visible skew
    stamp = 1.0
    scan = make_scan(traj, stamp, np.random.default_rng(0), azimuth_step_deg=1.0)
    p = scan.points
    xyz = np.stack([p["x"], p["y"], p["z"]], axis=1).astype(float)
    times = p["time"].astype(float)
    truth = _world_points(traj, stamp, xyz, times)

    imu_t = stamp + np.arange(0.0, SWEEP_S + 0.005, 0.005)
    gyro = np.zeros((imu_t.size, 3))
    gyro[:, 2] = traj.yaw_rate(imu_t)
    yaw0 = float(traj.yaw(np.array(stamp)))
    v_world = traj.velocity(np.array(stamp))
    v_body = np.array(
        [
            np.cos(yaw0) * v_world[0] + np.sin(yaw0) * v_world[1],
            -np.sin(yaw0) * v_world[0] + np.cos(yaw0) * v_world[1],
            0.0,
        ]
    )
    motion = SweepMotion.from_gyro(stamp, imu_t, gyro, v_body)
    start = _world_points(traj, stamp, deskew(xyz, times, motion), np.zeros_like(times))
    raw = _world_points(traj, stamp, xyz, np.zeros_like(times))

    err_deskewed = np.linalg.norm(start - truth, axis=1)
    err_raw = np.linalg.norm(raw - truth, axis=1)
    assert err_raw.max() > 0.3  # the skew is real: tens of centimetres at range
    assert err_deskewed.max() < 0.01  # constant-velocity translation model, 1 cm at most
    assert np.median(err_deskewed) < 0.1 * np.median(err_raw)


def test_deskew_edge_cases() -> None:
    still = SweepMotion.from_gyro(0.0, [], np.zeros((0, 3)), np.zeros(3))
    pts = np.array([[1.0, 2.0, 3.0]])
    np.testing.assert_allclose(deskew(pts, np.array([0.05]), still), pts)
    assert deskew(np.zeros((0, 3)), np.zeros(0), still).shape == (0, 3)
    # a sample before the sweep start sets the initial rate
    m = SweepMotion.from_gyro(1.0, [0.9], np.array([[0.0, 0.0, 1.0]]), np.zeros(3))
    out = deskew(np.array([[1.0, 0.0, 0.0]]), np.array([0.1]), m)
    np.testing.assert_allclose(out[0], [np.cos(0.1), np.sin(0.1), 0.0], atol=1e-12)
