"""The SlamEngine contract, run against both linear reference engines."""

from collections.abc import Callable

import numpy as np
import pytest

from estimation.slam.base import SlamEngine, SlamError
from estimation.slam.linear import GpsLagFilter, LandmarkSmoother
from estimation.slam.pose_factors import DuplicatePoseFactorError, PoseFactorError
from estimation.testbed.measurements import OdometryStep, PositionFix
from estimation.testbed.world import LinearWorld, RobotSpec, WorldConfig
from estimation.types import PoseFactor, TargetDetection

WORLD = LinearWorld(WorldConfig(seed=7, duration=10.0), [RobotSpec("r1")])
ENGINES: dict[str, Callable[[], SlamEngine]] = {
    "landmark_smoother": lambda: LandmarkSmoother(WORLD.prior("r1")),
    "gps_lag_filter": lambda: GpsLagFilter(WORLD.prior("r1"), lag=4.0),
}


@pytest.fixture(params=sorted(ENGINES))
def engine(request: pytest.FixtureRequest) -> SlamEngine:
    e = ENGINES[request.param]()
    for m in WORLD.stream("r1"):
        if not isinstance(m, TargetDetection):
            e.ingest(m)
    return e


def factor(stamps: tuple[float, ...], scale: float = 4.0, **meta: str) -> PoseFactor:
    n = 2 * len(stamps)
    rng = np.random.default_rng(len(stamps))
    a = rng.normal(size=(n, n))
    return PoseFactor(stamps, scale * (a @ a.T + np.eye(n)), rng.normal(size=n), dict(meta))


def snapshot(e: SlamEngine) -> tuple:
    pf = e.pose_marginal([9.0, 10.0])
    return pf.information.copy(), pf.information_vector.copy(), e.pose(10.0).position.copy()


def same(a: tuple, b: tuple) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


class TestSlamEngineContract:
    def test_ingest_reports_use_and_ignores_other_measurements(self, engine: SlamEngine) -> None:
        det = TargetDetection.create(10.0, "T1", [1.0, 0.0], np.eye(2))
        assert engine.ingest(det) is False
        step = OdometryStep.create(10.0, 10.5, [0.1, 0.0], 1e-3 * np.eye(2))
        assert engine.ingest(step) is True

    def test_pose_marginal_is_the_joint_in_requested_order(self, engine: SlamEngine) -> None:
        pf = engine.pose_marginal([9.5, 8.0])
        assert pf.stamps == (9.5, 8.0)
        assert pf.information.shape == (4, 4) and pf.information_vector.shape == (4,)
        assert np.allclose(pf.information, pf.information.T)
        assert np.linalg.eigvalsh(pf.information).min() > 0
        assert np.abs(pf.information[:2, 2:]).max() > 1e-6  # correlated, not block-diagonal
        swapped = engine.pose_marginal([8.0, 9.5])
        assert np.allclose(swapped.information, pf.information[np.ix_([2, 3, 0, 1], [2, 3, 0, 1])])
        mean = np.linalg.solve(pf.information, pf.information_vector)
        assert np.allclose(mean[:2], engine.pose(9.5).position[:2], atol=1e-9)

    def test_node_between_odometry_steps_changes_nothing_else(self, engine: SlamEngine) -> None:
        before = engine.pose_marginal([9.0, 9.5])
        mid = engine.pose_marginal([9.2])  # odometry stamps are every 0.5 s
        after = engine.pose_marginal([9.0, 9.5])
        assert np.allclose(after.information, before.information, rtol=1e-10, atol=1e-9)
        assert np.allclose(after.information_vector, before.information_vector, atol=1e-8)
        x9, x95 = engine.pose(9.0).position[:2], engine.pose(9.5).position[:2]
        x92 = np.linalg.solve(mid.information, mid.information_vector)
        assert np.allclose(x92, 0.6 * x9 + 0.4 * x95, atol=1e-9)
        # the new node is as uncertain as its neighbours or more
        p92 = np.linalg.inv(mid.information)
        p9 = np.linalg.inv(before.information)[:2, :2]
        assert np.trace(p92) >= np.trace(p9) - 1e-12

    @pytest.mark.parametrize("stamps", [[-1.0], [10.01], [12.0], [9.0, 9.0], [], [np.nan]])
    def test_impossible_stamps_raise_and_leave_state(
        self, engine: SlamEngine, stamps: list[float]
    ) -> None:
        snap, health = snapshot(engine), engine.health()
        with pytest.raises(SlamError):
            engine.pose_marginal(stamps)
        with pytest.raises(SlamError):
            engine.add_pose_factor(factor(tuple(stamps) or (11.0,)))
        assert same(snapshot(engine), snap) and engine.health() == health

    def test_pose_factor_added_once(self, engine: SlamEngine) -> None:
        base = snapshot(engine)
        f = factor((9.0, 9.7), factor_id="t/0")
        engine.add_pose_factor(f)
        once = snapshot(engine)
        assert not same(once, base)
        assert engine.health()["pose_factors"] == 1
        with pytest.raises(DuplicatePoseFactorError):
            engine.add_pose_factor(f)  # same object
        with pytest.raises(DuplicatePoseFactorError):
            engine.add_pose_factor(factor((9.0,), factor_id="t/0"))  # same id
        assert same(snapshot(engine), once) and engine.health()["pose_factors"] == 1
        engine.add_pose_factor(factor((9.0, 9.7)))  # equal content, new object: new info
        assert engine.health()["pose_factors"] == 2

    def test_pose_factor_changes_the_estimate_as_information_adds(self, engine: SlamEngine) -> None:
        before = engine.pose_marginal([9.0])
        f = PoseFactor((9.0,), 100.0 * np.eye(2), 100.0 * np.array([1.0, 2.0]))
        engine.add_pose_factor(f)
        after = engine.pose_marginal([9.0])
        assert np.allclose(after.information, before.information + 100.0 * np.eye(2), atol=1e-8)

    @pytest.mark.parametrize(
        "bad",
        [
            PoseFactor((9.0,), np.full((2, 2), np.nan), np.zeros(2)),
            PoseFactor((9.0,), np.eye(3), np.zeros(3)),
            PoseFactor((9.0, 9.5), np.eye(2), np.zeros(2)),
            PoseFactor((9.0,), np.diag([1.0, -1.0]), np.zeros(2)),
            PoseFactor((9.0,), np.array([[1.0, 0.5], [0.0, 1.0]]), np.zeros(2)),
            PoseFactor((9.0,), np.eye(2), np.array([0.0, np.inf])),
        ],
    )
    def test_malformed_pose_factors_raise_typed_errors(
        self, engine: SlamEngine, bad: PoseFactor
    ) -> None:
        snap, health = snapshot(engine), engine.health()
        with pytest.raises(PoseFactorError):
            engine.add_pose_factor(bad)
        assert same(snapshot(engine), snap) and engine.health() == health

    def test_pose_and_trajectory(self, engine: SlamEngine) -> None:
        est = engine.pose(9.5)
        assert est.stamp == 9.5 and est.position.shape == (3,)
        assert np.allclose(est.orientation_xyzw, [0, 0, 0, 1])
        assert np.linalg.norm(est.position[:2] - WORLD.robot_position("r1", 9.5)) < 1.0
        traj = engine.trajectory()
        stamps = [p.stamp for p in traj]
        assert stamps == sorted(stamps) and stamps[0] == 0.0 and stamps[-1] == 10.0
        with pytest.raises(SlamError):
            engine.pose(10.5)

    def test_odometry_must_be_contiguous(self, engine: SlamEngine) -> None:
        with pytest.raises(SlamError, match="contiguous"):
            engine.ingest(OdometryStep.create(9.5, 10.5, [0.1, 0.0], 1e-3 * np.eye(2)))


def test_fixed_lag_filter_refuses_stamps_older_than_its_lag() -> None:
    e = ENGINES["gps_lag_filter"]()
    for m in WORLD.stream("r1"):
        e.ingest(m)
    with pytest.raises(SlamError, match="older than the lag"):
        e.pose_marginal([5.0])
    with pytest.raises(SlamError, match="older than the lag"):
        e.add_pose_factor(factor((5.0, 9.0)))
    with pytest.raises(SlamError, match="older than the lag"):
        e.ingest(PositionFix.create(2.0, [0.0, 0.0], np.eye(2)))
    # old positions keep the estimate they had when they left the window
    assert np.linalg.norm(e.pose(2.0).position[:2] - WORLD.robot_position("r1", 2.0)) < 2.0
    assert e.health()["marginalized"] > 0
