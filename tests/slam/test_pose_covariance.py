"""``PoseEstimate.covariance`` from ``pose()``: world frame, ROS order, read-only.

Checks: the tangent → world conversion against finite perturbations of GTSAM's
``retract``; per engine a symmetric PSD 6x6 whose position block equals
``pose_marginal``'s covariance (noise inflated) at a node stamp to 1e-9; and that calling
``pose()`` leaves every later answer bit-identical (the field runtime replays runs
bit-exactly and calls ``pose()`` for its outputs only).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import gtsam
import numpy as np
import pytest
from lio_runs import config_for, stream
from synthetic import DATUM, make_run

from estimation.slam.base import SlamEngine
from estimation.slam.lidar_inertial import LidarInertialEngine
from estimation.slam.linear import GpsLagFilter, LandmarkSmoother
from estimation.slam.pose_covariance import (
    UNOBSERVED_VARIANCE,
    pose2_world_covariance,
    pose3_world_covariance,
)
from estimation.slam.wheel_gps import WheelGpsConfig, WheelGpsEngine
from estimation.testbed.world import LinearWorld, RobotSpec, WorldConfig
from estimation.types import TargetDetection

INFLATION = 2.0


def _world_jacobian(pose, eps: float = 1e-7) -> np.ndarray:
    """Columns: world (δt, δθ) of ``pose.retract(eps e_i)`` / eps (Pose2: yaw only)."""
    dim = pose.localCoordinates(pose).shape[0]
    cols = []
    for i in range(dim):
        moved = pose.retract(eps * np.eye(dim)[i])
        if isinstance(pose, gtsam.Pose2):
            d = np.r_[moved.translation() - pose.translation(), 0.0, 0.0, 0.0,
                      moved.theta() - pose.theta()]
        else:
            turn = moved.rotation().compose(pose.rotation().inverse())
            d = np.r_[moved.translation() - pose.translation(), gtsam.Rot3.Logmap(turn)]
        cols.append(d / eps)
    return np.array(cols).T


def test_pose3_tangent_to_world_matches_retract() -> None:
    rng = np.random.default_rng(1)
    pose = gtsam.Pose3(gtsam.Rot3.Ypr(0.7, -0.2, 0.3), gtsam.Point3(3.0, -1.0, 0.5))
    a = rng.normal(size=(6, 6))
    S = a @ a.T
    J = _world_jacobian(pose)
    np.testing.assert_allclose(pose3_world_covariance(pose, S), J @ S @ J.T, rtol=1e-5, atol=1e-6)


def test_pose2_tangent_to_world_matches_retract_and_marks_the_rest_unobserved() -> None:
    rng = np.random.default_rng(2)
    pose = gtsam.Pose2(2.0, 1.0, 2.4)
    a = rng.normal(size=(3, 3))
    S = a @ a.T
    J = _world_jacobian(pose)
    cov = pose2_world_covariance(pose, S)
    planar = np.ix_([0, 1, 5], [0, 1, 5])
    np.testing.assert_allclose(cov[planar], (J @ S @ J.T)[planar], rtol=1e-5, atol=1e-6)
    assert np.all(np.diag(cov)[[2, 3, 4]] == UNOBSERVED_VARIANCE)
    assert np.count_nonzero(cov[[2, 3, 4]]) == 3  # no correlation with x, y, yaw


# ---------------------------------------------------------------------------- engines
def _wheel_gps_run() -> tuple[Callable[[], SlamEngine], Sequence[object]]:
    run = make_run(11, duration=4.0)
    config = WheelGpsConfig(
        datum=DATUM, initial_pose=run.initial_pose, noise_inflation=INFLATION
    )
    return (lambda: WheelGpsEngine(config)), run.measurements


def _lidar_inertial_run() -> tuple[Callable[[], SlamEngine], Sequence[object]]:
    config = config_for(3, noise_inflation=INFLATION)
    return (lambda: LidarInertialEngine(config)), stream(3.0, 3)


RUNS = {"wheel_gps": _wheel_gps_run, "lidar_inertial": _lidar_inertial_run}


def _node_stamps(engine: SlamEngine) -> list[float]:
    return [p.stamp for p in engine.trajectory()]


def _snapshot(engine: SlamEngine) -> list[np.ndarray]:
    """Everything later answers depend on: the trajectory and a joint marginal at
    existing nodes (asking at node stamps creates nothing)."""
    traj = engine.trajectory()
    out = [np.array([p.stamp for p in traj])]
    out += [np.concatenate([p.position, p.orientation_xyzw]) for p in traj]
    stamps = _node_stamps(engine)
    f = engine.pose_marginal([stamps[0], stamps[len(stamps) // 2], stamps[-1]])
    return [*out, f.information, f.information_vector]


def _read_poses(engine: SlamEngine) -> None:
    """What the field outputs do: poses at the horizon, at nodes and between nodes."""
    stamps = _node_stamps(engine)
    h = engine.horizon()
    for s in {h, h - 0.0371, stamps[-1], 0.5 * (stamps[0] + stamps[-1]) + 0.0123}:
        if stamps[0] <= s <= h:
            assert engine.pose(s).covariance is not None


@pytest.fixture(scope="module", params=sorted(RUNS))
def ingested(request: pytest.FixtureRequest) -> SlamEngine:
    fresh, measurements = RUNS[request.param]()
    engine = fresh()
    for m in measurements:
        engine.ingest(m)
    return engine


def test_covariance_is_symmetric_psd_and_matches_the_marginal_at_nodes(ingested) -> None:
    stamps = _node_stamps(ingested)
    assert len(stamps) > 3
    for s in (stamps[1], stamps[len(stamps) // 2], stamps[-1]):
        cov = ingested.pose(s).covariance
        assert cov is not None and cov.shape == (6, 6)
        np.testing.assert_array_equal(cov, cov.T)
        assert np.linalg.eigvalsh(cov).min() > 0
        f = ingested.pose_marginal([s])
        assert f.metadata["noise_inflation"] == f"{INFLATION:g}"
        np.testing.assert_allclose(cov[:2, :2], np.linalg.inv(f.information), rtol=0, atol=1e-9)


def test_pose_leaves_every_later_answer_bit_identical(ingested) -> None:
    before = _snapshot(ingested)
    _read_poses(ingested)
    after = _snapshot(ingested)
    assert all(np.array_equal(a, b) for a, b in zip(before, after, strict=True))


@pytest.mark.parametrize("name", sorted(RUNS))
def test_reading_poses_during_a_run_changes_nothing(name: str) -> None:
    """Two engines ingest the same run; one also reads poses every 25 measurements."""
    fresh, measurements = RUNS[name]()
    quiet, reader = fresh(), fresh()
    reads = 0
    for i, m in enumerate(measurements):
        quiet.ingest(m)
        reader.ingest(m)
        if i % 25 == 0 and reader.horizon() > -np.inf:
            _read_poses(reader)
            reads += 1
    assert reads > 20
    a, b = _snapshot(quiet), _snapshot(reader)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_wheel_gps_covariance_off_nodes_is_that_of_a_node_there() -> None:
    """Past the newest node it is what a node appended there gets (up to the iSAM2
    linearization point; measured 0.4 % of the largest entry); between nodes it leaves
    the later node out, so it is at least the marginal (measured: eigenvalues of the
    difference -3e-6 and 2e-4 against a trace of 0.035)."""
    fresh, measurements = _wheel_gps_run()
    engine = fresh()
    for m in measurements:
        engine.ingest(m)
    stamps, h = _node_stamps(engine), engine.horizon()
    assert h > stamps[-1] + 0.02
    after, between = 0.5 * (stamps[-1] + h), 0.5 * (stamps[-3] + stamps[-2]) + 0.0031
    covs = [engine.pose(s).covariance for s in (after, between)]
    assert covs[0] is not None and covs[1] is not None
    appended = np.linalg.inv(engine.pose_marginal([after]).information)
    scale = np.abs(appended).max()
    np.testing.assert_allclose(covs[0][:2, :2], appended, rtol=0, atol=1e-2 * scale)
    split = np.linalg.inv(engine.pose_marginal([between]).information)
    assert np.linalg.eigvalsh(covs[1][:2, :2] - split).min() > -1e-3 * np.trace(split)
    assert np.trace(covs[1][:2, :2]) > np.trace(split)


# ---------------------------------------------------------------------------- linear engines
WORLD = LinearWorld(WorldConfig(seed=7, duration=6.0), [RobotSpec("r1")])


@pytest.mark.parametrize(
    "make",
    [lambda: LandmarkSmoother(WORLD.prior("r1")), lambda: GpsLagFilter(WORLD.prior("r1"), 3.0)],
    ids=["landmark_smoother", "gps_lag_filter"],
)
def test_linear_engines_covariance_is_the_marginal_anywhere(make) -> None:
    """Exact (linear model): at nodes and between them, before the node is inserted."""
    engine = make()
    for m in WORLD.stream("r1"):
        if not isinstance(m, TargetDetection):
            engine.ingest(m)
    nodes = _node_stamps(engine)
    for s in (nodes[-1], nodes[-2] + 0.137, 0.5 * (nodes[-3] + nodes[-2])):
        cov = engine.pose(s).covariance
        assert cov is not None
        np.testing.assert_allclose(
            cov[:2, :2], np.linalg.inv(engine.pose_marginal([s]).information), rtol=0, atol=1e-9
        )
        assert np.all(np.diag(cov)[2:] == UNOBSERVED_VARIANCE)
