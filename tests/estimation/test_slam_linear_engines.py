"""The two linear engines are different algorithms, and each is exact for its own data."""

import numpy as np

from estimation.centralized import CentralizedEstimator
from estimation.slam.linear import GpsLagFilter, LandmarkSmoother
from estimation.testbed.measurements import LandmarkObservation, PositionFix
from estimation.testbed.single_graph import reference_pose_name, single_graph
from estimation.testbed.world import LinearWorld, RobotSpec, WorldConfig
from estimation.types import TargetDetection

WORLD = LinearWorld(WorldConfig(seed=11, duration=12.0), [RobotSpec("r1")])
SLAM_DATA = [m for m in WORLD.stream("r1") if not isinstance(m, TargetDetection)]
STAMPS = [10.0, 10.3, 11.5, 12.0]


def feed(engine: object) -> dict[type, set[bool]]:
    used: dict[type, set[bool]] = {}
    for m in SLAM_DATA:
        used.setdefault(type(m), set()).add(engine.ingest(m))  # type: ignore[attr-defined]
    return used


def reference(use_landmarks: bool, use_gps: bool) -> CentralizedEstimator:
    return single_graph(
        "r1",
        WORLD.prior("r1"),
        SLAM_DATA,
        {},
        end_stamp=12.0,
        model=WORLD.model,
        use_landmarks=use_landmarks,
        use_gps=use_gps,
        extra_pose_stamps=STAMPS,
    )


def test_engines_use_different_measurements_and_structure() -> None:
    smoother, lag_filter = LandmarkSmoother(WORLD.prior("r1")), GpsLagFilter(WORLD.prior("r1"), 3.0)
    s_used, f_used = feed(smoother), feed(lag_filter)
    assert s_used[LandmarkObservation] == {True} and s_used[PositionFix] == {False}
    assert f_used[LandmarkObservation] == {False} and f_used[PositionFix] == {True}
    hs, hf = smoother.health(), lag_filter.health()
    assert hs["landmarks"] == len({m.landmark_id for m in SLAM_DATA if hasattr(m, "landmark_id")})
    assert hs["pose_nodes"] == 25  # every odometry stamp, 0..12 s every 0.5 s
    assert hf["marginalized"] > 0 and hf["pose_nodes"] <= 7  # only the last 3 s
    a, b = smoother.pose_marginal(STAMPS), lag_filter.pose_marginal(STAMPS)
    assert np.abs(a.information - b.information).max() > 1.0
    assert np.linalg.norm(smoother.pose(12.0).position - lag_filter.pose(12.0).position) > 1e-3


def test_landmark_smoother_equals_the_single_graph_of_its_data() -> None:
    smoother = LandmarkSmoother(WORLD.prior("r1"))
    feed(smoother)
    ref = reference(use_landmarks=True, use_gps=False)
    names = [reference_pose_name("r1", s) for s in STAMPS]
    mean, cov = ref.moments(names)
    pf = smoother.pose_marginal(STAMPS)
    assert np.abs(np.linalg.inv(pf.information) - cov).max() < 1e-9
    assert np.abs(np.linalg.solve(pf.information, pf.information_vector) - mean).max() < 1e-9
    for est in smoother.trajectory():
        mu, _ = ref.moments([reference_pose_name("r1", est.stamp)])
        assert np.abs(est.position[:2] - mu).max() < 1e-9


def test_gps_lag_filter_equals_the_single_graph_inside_its_lag() -> None:
    lag_filter = GpsLagFilter(WORLD.prior("r1"), 3.0)
    feed(lag_filter)
    ref = reference(use_landmarks=False, use_gps=True)
    names = [reference_pose_name("r1", s) for s in STAMPS]
    mean, cov = ref.moments(names)
    pf = lag_filter.pose_marginal(STAMPS)
    assert np.abs(np.linalg.inv(pf.information) - cov).max() < 1e-9
    assert np.abs(np.linalg.solve(pf.information, pf.information_vector) - mean).max() < 1e-9
    # outside the lag the filter keeps the (filtered, not smoothed) estimate it had
    mu_old, _ = ref.moments([reference_pose_name("r1", 2.0)])
    assert np.abs(lag_filter.pose(2.0).position[:2] - mu_old).max() > 1e-6
