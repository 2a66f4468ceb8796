"""``SlamEngine.horizon()`` beyond the shared contract (tests/slam/test_engine_contract.py).

The field estimator holds each detection until ``horizon()`` reaches its stamp. The
regression here is the 20 s field run: husky2's wheel-GPS engine refused detections
held only until the newest measurement of any kind, because the 200 Hz IMU runs
ahead of the 50 Hz wheel odometry that its nodes need.
"""

from __future__ import annotations

import numpy as np
import pytest
from synthetic import DATUM, make_run

from estimation.slam.base import SlamEngine, SlamError
from estimation.slam.linear import GpsLagFilter, LandmarkSmoother
from estimation.slam.wheel_gps import WheelGpsConfig, WheelGpsEngine
from estimation.testbed.measurements import OdometryStep
from estimation.testbed.world import LinearWorld, RobotSpec, WorldConfig
from estimation.types import GpsFix, ImuSample, PoseEstimate, PoseFactor, WheelOdometry


def test_wheel_gps_horizon_follows_the_odometry_not_the_imu() -> None:
    run = make_run(11, duration=3.0)
    engine = WheelGpsEngine(WheelGpsConfig(datum=DATUM, initial_pose=run.initial_pose))
    newest_any, newest_odometry, imu_ahead, gps = -np.inf, -np.inf, 0, False
    for m in run.measurements:
        engine.ingest(m)
        newest_any = max(newest_any, m.stamp)
        if isinstance(m, WheelOdometry):
            newest_odometry = m.stamp
        gps = gps or isinstance(m, GpsFix)  # the start waits for a fix (start_position.py)
        assert engine.horizon() == (newest_odometry if gps else -np.inf)
        if gps and isinstance(m, ImuSample) and m.stamp > newest_odometry + 1e-3:
            imu_ahead += 1
            if imu_ahead % 25 == 1:  # the old watermark is refused, the horizon is not
                with pytest.raises(SlamError, match="no motion data"):
                    engine.pose_marginal([newest_any])
                engine.pose_marginal([engine.horizon()])
    assert imu_ahead > 100


WORLD = LinearWorld(WorldConfig(seed=7, duration=4.0), [RobotSpec("r1")])


@pytest.mark.parametrize(
    "make",
    [
        lambda: LandmarkSmoother(WORLD.prior("r1")),
        lambda: GpsLagFilter(WORLD.prior("r1"), lag=2.0),
    ],
    ids=["landmark_smoother", "gps_lag_filter"],
)
def test_linear_engines_horizon_is_the_newest_odometry_node(make) -> None:
    engine: SlamEngine = make()
    assert engine.horizon() == WORLD.prior("r1").stamp
    engine.pose_marginal([engine.horizon()])
    steps = 0
    for m in WORLD.stream("r1"):
        engine.ingest(m)
        if isinstance(m, OdometryStep):
            steps += 1
            h = engine.horizon()
            assert h == pytest.approx(m.stamp, abs=1e-9)
            f = engine.pose_marginal([h])
            mean = np.linalg.solve(f.information, f.information_vector)
            engine.add_pose_factor(PoseFactor((h,), np.eye(2), mean))
            with pytest.raises(SlamError):
                engine.pose_marginal([h + 1e-3])
    assert steps >= 5


class _NoHorizon(SlamEngine):
    """An engine written before ``horizon()`` existed (as bridge/ros1/lio_sam.py was)."""

    def ingest(self, measurement: object) -> bool:
        return False

    def pose_marginal(self, stamps):  # type: ignore[no-untyped-def]
        raise SlamError("nothing")

    def add_pose_factor(self, factor: PoseFactor) -> None:
        raise SlamError("nothing")

    def pose(self, stamp: float) -> PoseEstimate:
        raise SlamError("nothing")


def test_the_default_horizon_names_the_engine_that_lacks_it() -> None:
    with pytest.raises(NotImplementedError, match="_NoHorizon does not report horizon"):
        _NoHorizon().horizon()
