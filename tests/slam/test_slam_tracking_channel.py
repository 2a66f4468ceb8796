"""The tracking module's SLAM-tracking channel filter over the GTSAM engines (issue 5).

estimation/tracking.py (paper steps 3-8) asks SLAM for the joint pose marginal, adds
(reply − CF) to its belief and sends back (its pose marginal − CF) with
``add_pose_factor``. That is exact only if SLAM's next reply holds the sent
information at full weight. The engines' ``noise_inflation`` k inflates the engine's
own factors and leaves pose factors and the reply alone, so after
``TrackingModule.exchange()`` the tracking belief's pose marginal equals SLAM's reply.
Before (``marginal_inflation``: own factors at face value, reply covariance x k) the
reply held the sent δ as δ/k, reply − CF carried −δ(1 − 1/k), and the belief lost
that much of its own information each cycle: :class:`ReplyInflated` reproduces that
engine and the same check fails on it.

Runs: the emulated sim_hw streams of tests/slam/emulated.py (8 s, seed 1, shared with
test_emulated_engines.py), detections released once the engine's ``horizon()``
reaches them, as field/estimator.py does, on the tracking grid (dt 0.5 s), 8 poses held.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest
from emulated import emulate, lio_config, perturbed_start

from estimation.models import ConstantVelocityModel
from estimation.slam.base import SlamEngine
from estimation.slam.lidar_inertial import LidarInertialEngine
from estimation.slam.wheel_gps import WheelGpsConfig, WheelGpsEngine
from estimation.tracking import TrackingModule
from estimation.types import PoseEstimate, PoseFactor, TargetDetection

SEED, DURATION, K = 1, 8.0, 2.0
DT = 0.5
START = 1.0
#: targets start from their true state with this variance (surveyed, like landmarks):
#: detections then inform the robot's absolute position, where SLAM's information is
#: weakest, so tracking's share of the pose information is large enough to see
TARGET_PRIOR_VARIANCE = 1e-3
#: Agreement after an exchange, per engine: (relative difference of each pose's position
#: variance, the trace of its 2x2 block; difference of the means in m). Not 1e-9: the
#: engines are nonlinear (adding δ moves the estimate, which rotates the world-frame
#: marginal; iSAM2 back-substitutes partially). Measured max with noise_inflation 2:
#: lidar-inertial 4.8e-5 / 2.3e-4 m, wheel-GPS 5.4e-4 / 1.3e-3 m; the former reply
#: inflation misses by at least 4.5e-3 (lidar) and 3.0e-2 (wheel) in variance.
TOLERANCE = {"lidar_inertial": (5e-4, 2e-3), "wheel_gps": (5e-3, 5e-3)}
ROBOT = {"lidar_inertial": "husky1", "wheel_gps": "husky2"}


def _run():
    return emulate(SEED, DURATION, ("husky1", "husky2"), ("husky1",))


def _engine(name: str, k: float) -> SlamEngine:
    run = _run()
    if name == "lidar_inertial":
        return LidarInertialEngine(lio_config(run, "husky1", k))
    start = perturbed_start(run.robots["husky2"], run.seed, 0.1, 0.05)
    return WheelGpsEngine(WheelGpsConfig(datum=run.datum, initial_pose=start, noise_inflation=k))


class ReplyInflated(SlamEngine):
    """The former ``marginal_inflation = k``: own factors at face value, reply covariance x k."""

    name = "reply_inflated"

    def __init__(self, engine: SlamEngine, k: float) -> None:
        self.engine, self.k = engine, k

    def ingest(self, measurement: object) -> bool:
        return self.engine.ingest(measurement)

    def horizon(self) -> float:
        return self.engine.horizon()

    def pose_marginal(self, stamps: Sequence[float]) -> PoseFactor:
        f = self.engine.pose_marginal(stamps)
        return PoseFactor(f.stamps, f.information / self.k, f.information_vector / self.k, {})

    def add_pose_factor(self, factor: PoseFactor) -> None:
        self.engine.add_pose_factor(factor)

    def pose(self, stamp: float) -> PoseEstimate:
        return self.engine.pose(stamp)


def _exchange_mismatch(tracking: TrackingModule, slam: SlamEngine) -> tuple[float, float]:
    """Belief vs SLAM's reply over the held poses: max relative difference of the
    position variances (trace of each 2x2 block: independent of the frame rotation)
    and max |Δ mean| (m)."""
    stamps = list(tracking.pose_stamps)
    names = [tracking.pose_variable(s) for s in stamps]
    mean_b, P_b = tracking.belief.marginal(names).to_moments()
    reply = slam.pose_marginal(stamps)
    P_s = np.linalg.inv(reply.information)
    mean_s = P_s @ reply.information_vector
    var_b, var_s = (np.array([np.trace(P[i : i + 2, i : i + 2]) for i in range(0, len(P), 2)])
                    for P in (P_b, P_s))
    return float(np.max(np.abs(var_b / var_s - 1.0))), float(np.max(np.abs(mean_b - mean_s)))


def _cycles(slam: SlamEngine, robot: str) -> tuple[list[tuple[float, float]], int]:
    """Feed the robot's streams; each released batch of detections is processed and its
    pose information sent back, every second batch by ``exchange()`` (then compared)."""
    run = _run()
    tracking = TrackingModule(
        robot, slam, model=ConstantVelocityModel(dt=DT, q=1e-4), start_stamp=START, max_poses=8
    )
    k0 = int(np.argmin(np.abs(run.target_t - START)))
    for tid, states in run.targets.items():
        tracking.add_target(tid, states[k0], TARGET_PRIOR_VARIANCE * np.eye(4))
    streams = run.robots[robot]
    detections = sorted((d for d in streams.detections if d.stamp >= START),
                        key=lambda d: d.stamp)
    mismatches, batches, i = [], 0, 0
    for m in streams.measurements:
        slam.ingest(m)
        batch = []
        while i < len(detections) and detections[i].stamp <= slam.horizon():
            batch.append(detections[i])
            i += 1
        for d in batch:
            grid = round(d.stamp / DT) * DT
            tracking.on_detection(
                TargetDetection(grid, d.target_id, d.relative_position, d.covariance)
            )
        if not batch:
            continue
        batches += 1
        if batches % 2:
            tracking.send_pose_information()  # the field's pattern; raises if SLAM refuses
        else:
            tracking.exchange()
            mismatches.append(_exchange_mismatch(tracking, slam))
    return mismatches, batches


@pytest.mark.parametrize("name", sorted(ROBOT))
def test_tracking_belief_equals_slam_after_each_exchange(name: str) -> None:
    slam = _engine(name, K)
    mismatches, batches = _cycles(slam, ROBOT[name])
    assert batches >= 10 and len(mismatches) >= 5
    assert slam.health()["pose_factors"] == batches  # every send accepted, none raised
    variance_tol, mean_tol = TOLERANCE[name]
    assert max(v for v, _ in mismatches) < variance_tol, mismatches
    assert max(m for _, m in mismatches) < mean_tol, mismatches


@pytest.mark.parametrize("name", sorted(ROBOT))
def test_inflating_the_reply_instead_breaks_the_channel_filter(name: str) -> None:
    """The former engine (reply covariance x k): the belief keeps too little of what it
    sent; every exchange misses by more than the tolerance."""
    mismatches, _ = _cycles(ReplyInflated(_engine(name, 1.0), K), ROBOT[name])
    assert min(v for v, _ in mismatches) > TOLERANCE[name][0], mismatches
