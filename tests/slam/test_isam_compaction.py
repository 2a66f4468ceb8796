"""``IsamGraph.compact`` (estimation/slam/gtsam_support.py): GTSAM keeps a null slot for
every removed factor, so a sliding window with replaced factors grew without bound;
``marginalize`` rebuilds iSAM2 from its live factors once ``dead_slots_max`` slots are
dead. Also a regression: a single state marginalized with every kept state ordered
once crashed GTSAM (CCOLAMD group numbers must stay below the variable count)."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from lio_runs import config_for, stream
from marginals import assert_marginals_agree
from wheel_world import START, steps, world

from estimation.geodesy import LocalTangentPlane
from estimation.slam.gtsam_support import IsamGraph, UpdateBatch
from estimation.slam.lidar_inertial import LidarInertialEngine
from estimation.slam.lidar_registration import RegistrationConfig
from estimation.slam.wheel_gps import WheelGpsConfig, WheelGpsEngine

NOISE = gtsam.noiseModel.Isotropic.Sigma(3, 0.1)


STEP = gtsam.Pose2(1.0, 0.0, 0.05)


def _truth(i: int) -> gtsam.Pose2:
    pose = gtsam.Pose2()
    for _ in range(i):
        pose = pose.compose(STEP)
    return pose


def _chain(graph: IsamGraph, first: int, last: int) -> None:
    """Odometry from ``first - 1`` to each new node, and a fix on the newest node
    (a few cm off the truth) replacing the one before (tagged): one dead slot per node."""
    rng = np.random.default_rng(first)
    for i in range(first, last + 1):
        batch = UpdateBatch()
        if i == 0:
            batch.add(gtsam.PriorFactorPose2(0, gtsam.Pose2(), NOISE))
        else:
            batch.add(gtsam.BetweenFactorPose2(i - 1, i, STEP, NOISE))
            batch.remove_tags += [("gps", i - 1)] if graph.has_tag(("gps", i - 1)) else []
        fix = _truth(i).compose(gtsam.Pose2(*rng.normal(0.0, [0.05, 0.05, 0.01])))
        batch.add(gtsam.PriorFactorPose2(i, fix, NOISE), ("gps", i))
        batch.values.insert(i, graph.isam.calculateEstimatePose2(i - 1).compose(STEP) if i else fix)
        graph.commit(batch)


def _slid(dead_slots_max: int) -> IsamGraph:
    graph = IsamGraph(dead_slots_max=dead_slots_max)
    _chain(graph, 0, 9)
    for start in range(10, 60, 10):
        _chain(graph, start, start + 9)
        kept = list(range(start, start + 10))
        graph.marginalize(list(range(start - 10, start)), kept)
    return graph


def test_a_single_state_marginalized_with_every_kept_state_ordered() -> None:
    graph = IsamGraph()
    _chain(graph, 0, 10)
    graph.marginalize([0], list(range(1, 11)))
    assert not graph.isam.valueExists(0)
    assert graph.graph_factor_count() == graph.active_factors


def _estimates(graph: IsamGraph, keys: range) -> tuple[np.ndarray, np.ndarray]:
    poses = [graph.isam.calculateEstimatePose2(k) for k in keys]
    means = np.array([[p.x(), p.y(), p.theta()] for p in poses])
    return means, np.array([graph.isam.marginalCovariance(k) for k in keys])


def test_compaction_changes_no_estimate_and_keeps_the_ledger() -> None:
    """At the moment of the rebuild, estimates and marginals are unchanged (measured:
    0.0), and the tags still name the right factors: a removal by tag afterwards."""
    graph = IsamGraph(dead_slots_max=10**9)
    _chain(graph, 0, 19)
    graph.marginalize(list(range(10)), list(range(10, 20)))
    assert graph.dead_slots() > 10
    means, covs = _estimates(graph, range(10, 20))
    graph.compact(list(range(10, 20)))
    assert graph.dead_slots() == 0 and graph.compactions == 1
    new_means, new_covs = _estimates(graph, range(10, 20))
    np.testing.assert_allclose(new_means, means, atol=1e-9)
    np.testing.assert_allclose(new_covs, covs, atol=1e-9)
    assert graph.graph_factor_count() == graph.active_factors == len(graph.live_factors())
    assert graph.tagged(("gps", 19)) is not None
    _chain(graph, 20, 20)  # removes ("gps", 19) by its tag
    assert not graph.has_tag(("gps", 19)) and graph.has_tag(("gps", 20))
    assert graph.graph_factor_count() == graph.active_factors


def test_marginalize_compacts_once_too_many_slots_are_dead() -> None:
    plain, compacted = _slid(10**9), _slid(8)
    assert plain.compactions == 0 and plain.dead_slots() > 50
    assert compacted.compactions == 5 and compacted.dead_slots() <= 8
    assert compacted.graph_factor_count() == compacted.active_factors
    assert plain.graph_factor_count() == plain.active_factors


def test_a_compacting_wheel_gps_engine_answers_like_one_that_does_not() -> None:
    """The emulated world's robot, 30 s with a 4 s window, rebuilt whenever 50 slots are
    dead, against the default engine: after a rebuild the estimate is the exact solution
    at iSAM2's linearization point where it was iSAM2's partial update of it, and the
    relinearization decisions that follow may differ, so the two could differ by
    iSAM2's own approximation (in the toy chain above, with cm between linearization
    point and estimate, by 2.6 cm). Here, measured: 0.0 in means and covariances;
    asserted at 1e-6 m and 1e-6 of the largest covariance entry."""
    w = world()
    ltp = LocalTangentPlane.from_datum(w.datum)
    config = WheelGpsConfig(datum=ltp, initial_pose=START, window_s=4.0, window_step_s=2.0)
    plain, compacted = WheelGpsEngine(config), WheelGpsEngine(config)
    compacted.graph.dead_slots_max = 50
    for _, measurements, _ in steps(w, 30.0):
        for m in measurements:
            plain.ingest(m)
            compacted.ingest(m)
    assert compacted.graph.compactions > 0 and compacted.graph.dead_slots() <= 50
    assert plain.graph.dead_slots() > 200
    assert compacted.health()["errors"] == 0
    horizon = compacted.horizon()
    assert_marginals_agree(plain, compacted, [horizon - 2.0, horizon], 1e-6, 1e-6)


def test_dead_slots_max_must_be_a_count() -> None:
    with pytest.raises(ValueError, match="dead_slots_max"):
        IsamGraph(dead_slots_max=-1)


def test_a_compacting_lidar_inertial_engine_answers_like_one_that_does_not() -> None:
    """The synthetic room (tests/slam/lio_runs.py), 12 s with a 3 s window, rebuilt
    whenever 20 slots are dead: one rebuild; measured: 0.0 in means and covariances)."""
    config = config_for(2, True, registration=RegistrationConfig(local_map_keyframes=2),
                        window_s=3.0, window_step_s=1.5)  # fmt: skip
    plain, compacted = LidarInertialEngine(config), LidarInertialEngine(config)
    compacted.graph.dead_slots_max = 20
    for m in stream(12.0, 2):
        plain.ingest(m)
        compacted.ingest(m)
    assert compacted.graph.compactions > 0
    assert compacted.graph.graph_factor_count() == compacted.graph.active_factors
    horizon = compacted.horizon()
    assert_marginals_agree(plain, compacted, [horizon - 1.0, horizon], 1e-6, 1e-6)
