"""The linear testbed world: reproducibility, range limits, stream order, validation."""

import numpy as np
import pytest

from estimation.testbed.measurements import (
    LandmarkObservation,
    MeasurementError,
    OdometryStep,
    PositionFix,
)
from estimation.testbed.world import LinearWorld, RobotSpec, TargetSpec, WorldConfig
from estimation.types import TargetDetection

ROBOTS = [RobotSpec("r1", radius=8.0), RobotSpec("r2", center=(10.0, 0.0), phase=1.0)]
TARGETS = [
    TargetSpec("T1", (5.0, 0.2, 0.0, 0.1), (0.1, 0.1), 0.3),
    TargetSpec("T2", (-20.0, 0.5, 5.0, 0.0)),
]


def world(seed: int = 4, **kw: float) -> LinearWorld:
    return LinearWorld(WorldConfig(seed=seed, duration=12.0, **kw), ROBOTS, TARGETS)


def flatten(m: object) -> tuple:
    values = []
    for attr in m.__slots__:  # type: ignore[attr-defined]
        v = getattr(m, attr)
        values.append(tuple(np.ravel(v)) if isinstance(v, np.ndarray) else v)
    return (type(m).__name__, *values)


def test_same_seed_same_world_different_seed_different_noise() -> None:
    a, b, c = world(4), world(4), world(5)
    for robot in ("r1", "r2"):
        assert [flatten(m) for m in a.stream(robot)] == [flatten(m) for m in b.stream(robot)]
        assert flatten(a.prior(robot)) == flatten(b.prior(robot))
        assert [flatten(m) for m in a.stream(robot)] != [flatten(m) for m in c.stream(robot)]
    assert np.array_equal(a.target_state("T1", 12.0), b.target_state("T1", 12.0))
    assert not np.array_equal(a.target_state("T1", 12.0), c.target_state("T1", 12.0))


def test_detections_follow_eq9_within_the_range_limit_only() -> None:
    w = world(4, detection_range=12.0, detection_sigma=1e-6)
    out_of_range = 0
    for robot in ("r1", "r2"):
        seen = {(round(d.stamp, 6), d.target_id): d for d in w.detections(robot)}
        for k in range(7, 121, 7):
            stamp = round(k * 0.1, 9)
            for tid in ("T1", "T2"):
                rel = w.robot_position(robot, stamp) - w.target_state(tid, stamp)[[0, 2]]
                key = (round(stamp, 6), tid)
                if np.linalg.norm(rel) <= 12.0:
                    assert key in seen
                    assert np.allclose(seen[key].relative_position, rel, atol=1e-4)
                else:
                    out_of_range += 1
                    assert key not in seen
    assert out_of_range > 0  # the limit was exercised
    assert len(w.detections("r1")) > 0


def test_landmark_observations_respect_their_range() -> None:
    w = world(4, landmark_range=6.0)
    obs = [m for m in w.stream("r1") if isinstance(m, LandmarkObservation)]
    assert obs
    for o in obs:
        d = w.landmarks[o.landmark_id] - w.robot_position("r1", o.stamp)
        assert np.linalg.norm(d) <= 6.0


def test_stream_releases_a_detection_after_the_odometry_covering_it() -> None:
    w = world(4)
    latest_odometry = 0.0
    kinds = set()
    for m in w.stream("r1"):
        kinds.add(type(m))
        if isinstance(m, OdometryStep):
            assert m.start_stamp == pytest.approx(latest_odometry)
            latest_odometry = m.stamp
        else:
            assert m.stamp <= latest_odometry + 1e-9
    assert kinds == {OdometryStep, LandmarkObservation, PositionFix, TargetDetection}


def test_odometry_is_true_displacement_plus_noise() -> None:
    w = world(4, odometry_sigma=1e-7)
    for m in w.stream("r1"):
        if isinstance(m, OdometryStep):
            truth = w.robot_position("r1", m.stamp) - w.robot_position("r1", m.start_stamp)
            assert np.allclose(m.displacement, truth, atol=1e-5)
            assert np.allclose(m.covariance, 1e-14 * (m.stamp - m.start_stamp) * np.eye(2))


def test_rates_must_be_multiples_of_dt() -> None:
    with pytest.raises(ValueError, match="multiple of dt"):
        LinearWorld(WorldConfig(odometry_period=0.25), ROBOTS)


@pytest.mark.parametrize(
    "build",
    [
        lambda: OdometryStep.create(0.0, 1.0, [np.nan, 0.0], np.eye(2)),
        lambda: OdometryStep.create(1.0, 1.0, [0.0, 0.0], np.eye(2)),
        lambda: OdometryStep.create(0.0, 1.0, [0.0, 0.0, 0.0], np.eye(2)),
        lambda: LandmarkObservation.create(0.0, "L1", [1.0, 2.0], [[1.0, 2.0], [2.0, 1.0]]),
        lambda: LandmarkObservation.create(0.0, "", [1.0, 2.0], np.eye(2)),
        lambda: PositionFix.create(np.inf, [1.0, 2.0], np.eye(2)),
        lambda: PositionFix.create(0.0, [1.0, 2.0], np.eye(3)),
    ],
)
def test_malformed_measurements_are_rejected(build: object) -> None:
    with pytest.raises(MeasurementError):
        build()  # type: ignore[operator]
