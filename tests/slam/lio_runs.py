"""Shared runs of the lidar-inertial engine on the synthetic room (tests helper).

Tests use a 0.4 deg azimuth step (half the VLP-16's points) to keep CPU modest;
the benchmark runs the full 0.2 deg geometry.
"""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache

import numpy as np
from synthetic_lidar import Trajectory, measurement_stream, truth_pose

from estimation.slam.lidar_inertial import LidarInertialEngine, LioConfig

AZIMUTH_STEP_DEG = 0.4
TRAJ = Trajectory()


@lru_cache(maxsize=8)
def stream(duration: float, seed: int) -> tuple:
    return tuple(measurement_stream(TRAJ, duration, seed, azimuth_step_deg=AZIMUTH_STEP_DEG))


def config_for(seed: int, perturb: bool = True, **overrides) -> LioConfig:
    """A config whose initial pose is the truth perturbed by a draw from its own prior,
    so that the absolute marginals can be checked for consistency."""
    base = LioConfig(**overrides)
    rng = np.random.default_rng(1000 + seed)
    p0, yaw0 = truth_pose(TRAJ, 0.0)
    scale = 1.0 if perturb else 0.0
    p = p0 + scale * rng.normal(0.0, base.initial_position_sigma, 3)
    yaw = yaw0 + scale * rng.normal(0.0, base.initial_yaw_sigma)
    return replace(base, initial_position=tuple(float(v) for v in p), initial_yaw=float(yaw))


def run(duration: float, seed: int, perturb: bool = True, **overrides) -> LidarInertialEngine:
    engine = LidarInertialEngine(config_for(seed, perturb, **overrides))
    for m in stream(duration, seed):
        engine.ingest(m)
    return engine


def planar_truth(stamps) -> np.ndarray:
    return np.concatenate([truth_pose(TRAJ, s)[0][:2] for s in stamps])


class LidarRun:
    """A full-rate stream (VLP-16 0.2 deg, 10 Hz; IMU 200 Hz) for benchmarks/slam.py."""

    def __init__(self, seed: int, duration: float, traj: Trajectory) -> None:
        self.traj = traj
        self.measurements = measurement_stream(traj, duration, seed, azimuth_step_deg=0.2)
        p0, yaw0 = truth_pose(traj, 0.0)
        self.initial_pose = (float(p0[0]), float(p0[1]), yaw0)

    def truth_at(self, t: float) -> np.ndarray:
        return truth_pose(self.traj, t)[0]


def make_lidar_run(seed: int, duration: float) -> LidarRun:
    """Slow pass through the room (0.5 m/s: 12 s fit between the walls)."""
    return LidarRun(seed, duration, Trajectory(x0=-3.0, speed=0.5, amp=0.8, omega=0.5))


def lidar_engine(run: LidarRun) -> LidarInertialEngine:
    x, y, yaw = run.initial_pose
    p0 = truth_pose(run.traj, 0.0)[0]
    return LidarInertialEngine(LioConfig(initial_position=(x, y, float(p0[2])), initial_yaw=yaw))
