"""Lidar scans that arrive after the tracking module created a node past their stamp.

A scan is stamped at its sweep start and delivered after the sweep; the tracking
module may meanwhile have asked for the pose at the sweep end. Here every scan is
delivered once the motion data (200 Hz IMU, 50 Hz wheels) reach 0.2 s past its stamp,
and a query at ``stamp + offset`` comes either before the scan ("late", the field
situation) or after it ("first", the order the engine used to need). Both orders must
give the same keyframes, and nearly the same estimates.
"""

from __future__ import annotations

import itertools

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import B, V, X
from lio_runs import TRAJ, config_for, stream
from scipy.spatial.transform import Rotation

from estimation.slam.lidar_inertial import LidarInertialEngine
from estimation.types import ImuSample, LidarScan, WheelOdometry

DURATION, SEED = 3.0, 4
DELIVERY_DELAY = 0.2
#: offsets of the query after the scan stamp: inside the sweep (the keyframe splits the
#: query's edge) and at the sweep start itself (the keyframe takes the query's node)
OFFSETS = {"split": 0.0863, "same_stamp": 0.0}


def _wheel(stamp: float) -> WheelOdometry:
    t = np.array(stamp)
    v = float(np.linalg.norm(TRAJ.velocity(t)))
    return WheelOdometry(stamp, 0.0, 0.0, v, float(TRAJ.yaw_rate(t)))


def _run(offset: float, late: bool) -> LidarInertialEngine:
    measurements = stream(DURATION, SEED)
    scans = [m for m in measurements if isinstance(m, LidarScan)]
    engine = LidarInertialEngine(config_for(SEED))
    for m in (m for m in measurements if isinstance(m, ImuSample)):
        while scans and m.stamp > scans[0].stamp + DELIVERY_DELAY + 1e-9:
            scan = scans.pop(0)
            query = scan.stamp + offset
            started = engine.horizon() > -np.inf
            if late and started:
                engine.pose_marginal([query])
            engine.ingest(scan)
            if not late and started and engine.states.chain.find(query) is None:
                engine.pose_marginal([query])
        if round(m.stamp * 200) % 4 == 0:
            engine.ingest(_wheel(m.stamp))
        engine.ingest(m)
    return engine


@pytest.fixture(scope="module", params=sorted(OFFSETS))
def runs(request: pytest.FixtureRequest) -> tuple[LidarInertialEngine, LidarInertialEngine]:
    offset = OFFSETS[request.param]
    return _run(offset, late=True), _run(offset, late=False)


def test_late_scans_make_the_same_keyframes(runs) -> None:
    late, first = runs
    h_late, h_first = late.health(), first.health()
    assert h_late["scans_out_of_order"] == 0 == h_first["scans_out_of_order"]
    assert h_late["registration_failures"] == 0
    assert h_late["keyframes"] == h_first["keyframes"] >= 4
    assert h_late["keyframes_late"] == h_late["keyframes"] - 1  # all but the first
    assert h_first["keyframes_late"] == 0
    kf = [[n.stamp for n in e.states.chain.nodes if n.keyframe] for e in runs]
    assert kf[0] == kf[1]
    assert [n.stamp for n in late.states.chain.nodes] == [n.stamp for n in first.states.chain.nodes]


def test_late_scans_give_the_estimates_of_scans_first(runs) -> None:
    """The graphs have the same nodes and factor structure; the factors differ only
    where the other update order moved the linearization point (GICP converges from a
    slightly different initial guess: registrations differ by <= 0.25 mm / 0.16 mrad).
    Measured on seed 4: trajectories agree to 0.92 mm and 0.65 mrad, the marginal means
    to 1.03 mm and the covariances to 5e-4 of their largest entry (position sigmas are
    13-33 mm); asserted with about 5x margin."""
    late, first = runs
    for a, b in zip(late.trajectory(), first.trajectory(), strict=True):
        assert a.stamp == b.stamp
        np.testing.assert_allclose(a.position, b.position, atol=5e-3)
        turn = Rotation.from_quat(a.orientation_xyzw).inv() * Rotation.from_quat(b.orientation_xyzw)
        assert turn.magnitude() < 3e-3
    stamps = [DURATION - 1.2345, DURATION - 0.5, late.horizon()]
    f_late, f_first = late.pose_marginal(stamps), first.pose_marginal(stamps)
    cov_late, cov_first = np.linalg.inv(f_late.information), np.linalg.inv(f_first.information)
    assert np.abs(cov_late - cov_first).max() < 5e-3 * np.abs(cov_first).max()
    np.testing.assert_allclose(
        np.linalg.solve(f_late.information, f_late.information_vector),
        np.linalg.solve(f_first.information, f_first.information_vector),
        atol=5e-3,
    )


def test_edges_after_late_keyframes_are_rebuilt_right(runs) -> None:
    """Each consecutive node pair has one IMU factor over exactly its interval, on the
    bias of the newest keyframe at or before its start, and one wheel factor with the
    wheel motion of exactly that interval."""
    late, _ = runs
    states = late.states
    nodes = states.chain.nodes
    assert states.wheel is not None
    bias = None
    for a, b in itertools.pairwise(nodes):
        bias = a.bias_index if a.keyframe else bias
        assert a.bias_index == bias
        imu = states.graph.tagged(("imu", a.index))
        assert isinstance(imu, gtsam.ImuFactor)
        assert list(imu.keys()) == [X(a.index), V(a.index), X(b.index), V(b.index), B(bias)]
        dt = imu.preintegratedMeasurements().deltaTij()
        assert dt == pytest.approx(b.stamp - a.stamp, abs=1e-9)
        wheel = states.graph.tagged(("wheel", a.index))
        assert isinstance(wheel, gtsam.BetweenFactorPose3)
        assert list(wheel.keys()) == [X(a.index), X(b.index)]
        expected, _ = states.wheel.between(a.stamp, b.stamp)
        assert wheel.measured().equals(expected, 1e-12)
    assert states.graph.graph_factor_count() == states.graph.active_factors
    imu_factors = sum(isinstance(f, gtsam.ImuFactor) for f in states.graph.live_factors())
    assert imu_factors == len(nodes) - 1


def test_scans_at_or_before_the_newest_keyframe_stay_out_of_order(runs) -> None:
    engine, _ = runs
    newest = max(n.stamp for n in engine.states.chain.nodes if n.keyframe)
    old = next(m for m in stream(DURATION, SEED) if isinstance(m, LidarScan))
    counts = engine.health()
    for stamp in (newest, newest - 0.3):
        assert engine.ingest(LidarScan(stamp, old.points)) is False
    after = engine.health()
    assert after["scans_out_of_order"] == counts["scans_out_of_order"] + 2
    assert after["nodes"] == counts["nodes"] and after["keyframes"] == counts["keyframes"]
