"""The ``SlamEngine`` contract (estimation/slam/base.py), run against every engine.

To add an engine, add a factory to ``ENGINES``: it returns a :class:`Scenario` with
an engine that has ingested a short run, and a truth function (stamp → XY). Engines
must report ``health()['state']`` and ``health()['factors']`` (active graph factors).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pytest
from lio_runs import config_for, planar_truth, stream
from synthetic import DATUM, make_run

from estimation.slam.base import SlamEngine, SlamError
from estimation.slam.lidar_inertial import LidarInertialEngine
from estimation.slam.wheel_gps import WheelGpsConfig, WheelGpsEngine
from estimation.types import PoseFactor


@dataclass
class Scenario:
    engine: SlamEngine
    truth_xy: Callable[[float], np.ndarray]
    first: float  # stamp of the first pose
    last: float  # newest ingested stamp
    unused: object  # a measurement this engine does not use
    #: how far past ``horizon()`` the engine still answers by design (extrapolation)
    answers_past_horizon: float
    fresh: Callable[[], SlamEngine]  # a new engine that has ingested nothing
    measurements: Sequence[object]  # what ``engine`` ingested, in order


def _ingested(fresh: Callable[[], SlamEngine], measurements: Sequence[object]) -> SlamEngine:
    engine = fresh()
    for m in measurements:
        engine.ingest(m)
    return engine


def _wheel_gps() -> Scenario:
    run = make_run(11, duration=5.0)

    def fresh() -> SlamEngine:
        return WheelGpsEngine(WheelGpsConfig(datum=DATUM, initial_pose=run.initial_pose))

    engine = _ingested(fresh, run.measurements)
    truth = run.truth_at
    return Scenario(
        engine, lambda t: truth(t)[:2], 0.0, 5.0, object(), 0.0, fresh, run.measurements
    )


def _lidar_inertial() -> Scenario:
    config = config_for(3)
    measurements = stream(4.0, 3)

    def fresh() -> SlamEngine:
        return LidarInertialEngine(config)

    engine = _ingested(fresh, measurements)
    return Scenario(
        engine, lambda t: planar_truth([t]), 0.0, 4.0, object(), config.max_extrapolation,
        fresh, measurements,
    )


#: The linear reference engines (estimation/slam/linear.py) have their own contract test
#: (tests/estimation/test_slam_linear_contract.py): they consume the linear testbed's
#: measurement types, report no ``state``/``factors`` and the fixed-lag filter refuses
#: stamps older than its lag, so they do not fit this parametrisation.
ENGINES: dict[str, Callable[[], Scenario]] = {
    "wheel_gps": _wheel_gps,
    "lidar_inertial": _lidar_inertial,
}


@pytest.fixture(params=sorted(ENGINES), scope="module")
def scenario(request: pytest.FixtureRequest) -> Scenario:
    return ENGINES[request.param]()


class TestSlamEngineContract:
    def test_unused_measurements_are_refused_not_raised(self, scenario: Scenario) -> None:
        assert scenario.engine.ingest(scenario.unused) is False

    def test_joint_marginal_is_a_proper_factor_in_stamp_order(self, scenario: Scenario) -> None:
        stamps = [scenario.last - 0.0137, scenario.first + 1.2345, scenario.last - 2.5]
        f = scenario.engine.pose_marginal(stamps)
        assert isinstance(f, PoseFactor) and f.stamps == tuple(stamps)
        assert f.information.shape == (6, 6) and f.information_vector.shape == (6,)
        np.testing.assert_allclose(f.information, f.information.T, atol=1e-9)
        assert np.linalg.eigvalsh(f.information).min() > 0
        mean = np.linalg.solve(f.information, f.information_vector)
        for i, t in enumerate(stamps):
            np.testing.assert_allclose(mean[2 * i : 2 * i + 2], scenario.truth_xy(t), atol=1.5)
            np.testing.assert_allclose(
                mean[2 * i : 2 * i + 2], scenario.engine.pose(t).position[:2], atol=1e-6
            )
        # The same stamps in another order are the same joint, permuted.
        g = scenario.engine.pose_marginal([stamps[2], stamps[0]])
        cov = np.linalg.inv(f.information)
        sub = np.ix_([4, 5, 0, 1], [4, 5, 0, 1])
        np.testing.assert_allclose(np.linalg.inv(g.information), cov[sub], rtol=1e-6, atol=1e-9)

    def test_marginal_requests_outside_the_run_are_typed_errors(self, scenario: Scenario) -> None:
        engine = scenario.engine
        for bad in ([scenario.first - 10.0], [scenario.last + 10.0], [], [2.0, 2.0]):
            with pytest.raises(SlamError):
                engine.pose_marginal(bad)

    def test_pose_factor_adds_its_information_once(self, scenario: Scenario) -> None:
        engine = scenario.engine
        stamps = [scenario.last - 1.111, scenario.last - 0.333]
        before = engine.pose_marginal(stamps)
        factors_before = int(engine.health()["factors"])
        mean = np.linalg.solve(before.information, before.information_vector)
        lam = np.diag([4.0, 2.0, 3.0, 5.0])
        engine.add_pose_factor(PoseFactor(tuple(stamps), lam, lam @ mean))
        after = engine.pose_marginal(stamps)
        assert int(engine.health()["factors"]) == factors_before + 1
        np.testing.assert_allclose(
            after.information, before.information + lam, rtol=2e-3, atol=1e-3
        )
        with pytest.raises(SlamError):
            engine.add_pose_factor(PoseFactor(tuple(stamps), lam, lam @ mean))
        assert int(engine.health()["factors"]) == factors_before + 1

    def test_bad_pose_factor_is_a_typed_error(self, scenario: Scenario) -> None:
        bad = PoseFactor((scenario.last - 0.5,), -np.eye(2), np.zeros(2))
        with pytest.raises(SlamError):
            scenario.engine.add_pose_factor(bad)

    def test_trajectory_and_health(self, scenario: Scenario) -> None:
        traj = scenario.engine.trajectory()
        stamps = [p.stamp for p in traj]
        assert len(traj) > 2 and stamps == sorted(stamps)
        for p in traj:
            np.testing.assert_allclose(np.linalg.norm(p.orientation_xyzw), 1.0, atol=1e-9)
        health = scenario.engine.health()
        assert health["state"] in {"ok", "degraded"}
        assert isinstance(health["factors"], int)

    def test_the_horizon_is_answered_and_stamps_past_it_are_refused(
        self, scenario: Scenario
    ) -> None:
        engine = scenario.engine
        h = engine.horizon()
        assert scenario.first <= h <= scenario.last + 0.2
        f = engine.pose_marginal([h])
        assert f.stamps == (h,) and np.linalg.eigvalsh(f.information).min() > 0
        nodes = engine.health()["nodes"]
        past = h + scenario.answers_past_horizon + 0.05
        with pytest.raises(SlamError):
            engine.pose_marginal([past])
        with pytest.raises(SlamError):
            engine.add_pose_factor(PoseFactor((past,), np.eye(2), np.zeros(2)))
        assert engine.health()["nodes"] == nodes  # refused requests create nothing
        assert engine.horizon() == h  # queries do not move it

    def test_the_horizon_never_decreases_and_is_always_answerable(
        self, scenario: Scenario
    ) -> None:
        """Ingest the run again, one measurement at a time: ``-inf`` until the engine can
        answer, then non-decreasing; about every 0.5 s a marginal and a pose factor at
        the horizon are accepted (what the field estimator does with held detections)."""
        engine = scenario.fresh()
        assert engine.horizon() == -np.inf
        previous, checked, next_check = -np.inf, 0, scenario.first + 0.25
        for m in scenario.measurements:
            engine.ingest(m)
            h = engine.horizon()
            assert h >= previous
            previous = h
            if h >= next_check:
                f = engine.pose_marginal([h])
                mean = np.linalg.solve(f.information, f.information_vector)
                engine.add_pose_factor(PoseFactor((h,), 0.01 * np.eye(2), 0.01 * mean))
                assert engine.horizon() == h
                checked += 1
                next_check = h + 0.5
        assert checked >= 6 and previous >= scenario.last - 0.05
        assert int(engine.health()["pose_factors"]) == checked
