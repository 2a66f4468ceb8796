"""The reference's sparse marginals equal GTSAM's own on a graph Cholesky can factor."""

from __future__ import annotations

import gtsam
import numpy as np

from estimation.slam.reference import SparseMarginals


def _loop_graph() -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """A Pose2 loop with a prior, odometry, one loop closure and a vector key."""
    rng = np.random.default_rng(3)
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    odo = gtsam.noiseModel.Diagonal.Sigmas([0.1, 0.05, 0.02])
    graph.add(gtsam.PriorFactorPose2(0, gtsam.Pose2(), gtsam.noiseModel.Isotropic.Sigma(3, 0.01)))
    pose = gtsam.Pose2()
    for k in range(1, 12):
        step = gtsam.Pose2(1.0, 0.0, 0.5)
        graph.add(gtsam.BetweenFactorPose2(k - 1, k, step, odo))
        pose = pose.compose(step)
        values.insert(k - 1, pose.compose(gtsam.Pose2(*rng.normal(0, 0.05, 3))))
    values.insert(11, pose)
    graph.add(gtsam.BetweenFactorPose2(0, 11, gtsam.Pose2(0.3, -0.2, 0.1), odo))
    values.insert(100, np.array([1.0, 2.0]))
    graph.add(gtsam.PriorFactorVector(100, np.zeros(2), gtsam.noiseModel.Isotropic.Sigma(2, 2.0)))
    return graph, values


def test_sparse_marginals_equal_gtsam_marginals() -> None:
    graph, values = _loop_graph()
    result = gtsam.LevenbergMarquardtOptimizer(graph, values).optimize()
    wanted = [0, 5, 11, 100]
    mine = SparseMarginals(graph, result, wanted)
    theirs = gtsam.Marginals(graph, result)
    for key in wanted:
        expected = theirs.marginalCovariance(key)
        np.testing.assert_allclose(mine.covariance(key), expected, rtol=1e-8, atol=1e-12)
