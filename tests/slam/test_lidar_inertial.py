"""Lidar-inertial engine on the synthetic room: accuracy, consistency, graph hygiene."""

from __future__ import annotations

import numpy as np
import pytest
from lio_runs import TRAJ, planar_truth, run
from scipy.stats import chi2
from synthetic_lidar import truth_pose

from estimation.slam.base import SlamError
from estimation.slam.pose_factors import DuplicatePoseFactorError
from estimation.types import PoseFactor

#: Documented bound: planar ATE on the 3 s synthetic run started at the true pose
#: (measured about 2 mm; the other tests start from a pose drawn from the prior).
ATE_BOUND_M = 0.01


@pytest.fixture(scope="module")
def engine():
    return run(3.0, seed=1, perturb=False)


def test_trajectory_ate_within_bound(engine) -> None:
    traj = engine.trajectory()
    assert len(traj) >= 4
    err = [np.linalg.norm(e.position[:2] - truth_pose(TRAJ, e.stamp)[0][:2]) for e in traj]
    ate = float(np.sqrt(np.mean(np.square(err))))
    assert ate < ATE_BOUND_M
    h = engine.health()
    assert h["registration_failures"] == 0 and h["scans_few_points"] == 0
    assert h["keyframes"] == len(traj)


def test_factor_count_after_updates_has_no_double_counting(engine) -> None:
    k = engine.health()["keyframes"]
    # 3 priors + per new keyframe: IMU factor, bias random walk, registration
    assert engine.graph.active_factors == 3 + 3 * (k - 1)
    assert engine.graph.graph_factor_count() == engine.graph.active_factors
    assert engine.graph.updates == k
    before = engine.graph.active_factors
    engine.pose_marginal([1.234])  # interior stamp: one IMU edge becomes two
    assert engine.graph.active_factors == before + 1
    assert engine.graph.graph_factor_count() == engine.graph.active_factors
    engine.pose_marginal([1.234])  # the node exists now: nothing is added
    assert engine.graph.active_factors == before + 1


def test_pose_marginal_creates_interpolated_nodes_not_snapped(engine) -> None:
    stamps = [0.55, 1.37, 2.71]
    nodes_before = engine.health()["nodes"]
    pf = engine.pose_marginal(stamps)
    assert engine.health()["nodes"] == nodes_before + 3
    assert pf.stamps == tuple(stamps) and pf.information.shape == (6, 6)
    mean = np.linalg.solve(pf.information, pf.information_vector)
    err = mean - planar_truth(stamps)
    assert np.abs(err).max() < 0.01
    keyframes = [e for e in engine.trajectory() if e.stamp not in stamps]
    for s, m in zip(stamps, mean.reshape(-1, 2), strict=True):
        nearest = min(keyframes, key=lambda e: abs(e.stamp - s))
        assert np.linalg.norm(nearest.position[:2] - m) > 0.05  # not the keyframe's position
        np.testing.assert_allclose(engine.pose(s).position[:2], m, atol=1e-9)


def test_pose_marginal_rejects_bad_stamps(engine) -> None:
    with pytest.raises(SlamError):
        engine.pose_marginal([-1.0])
    with pytest.raises(SlamError):
        engine.pose_marginal([100.0])
    with pytest.raises(SlamError):
        engine.pose_marginal([1.0, 1.0])
    with pytest.raises(SlamError):
        engine.pose(float("nan"))


@pytest.mark.slow
def test_pose_marginal_nees_is_not_overconfident() -> None:
    """Absolute NEES (initial pose drawn from its prior) and relative NEES (displacement
    between two stamps) over four seeds. The initial prior is tight (0.2 mrad yaw, 1 mm),
    so the uncertainty is that of the chained registrations, not of the prior.
    Measured (6 seeds): NEES/dof 0.81 absolute, 0.36 relative with the default
    inflation 4; 0.96 / 0.45 with inflation 1 (the sigma floors dominate on clean data)."""
    stamps = [0.75, 1.65, 2.45]
    abs_nees, rel_nees = [], []
    for seed in range(4):
        eng = run(2.6, seed=seed, initial_yaw_sigma=2e-4, initial_position_sigma=1e-3)
        pf = eng.pose_marginal(stamps)
        P = np.linalg.inv(pf.information)
        e = P @ pf.information_vector - planar_truth(stamps)
        abs_nees.append(float(e @ pf.information @ e))
        D = np.hstack([-np.eye(2), np.zeros((2, 2)), np.eye(2)])  # p(2.45) - p(0.75)
        d = D @ e
        rel_nees.append(float(d @ np.linalg.solve(D @ P @ D.T, d)))
    assert sum(abs_nees) < chi2.ppf(0.99, 6 * 4)
    assert sum(rel_nees) < chi2.ppf(0.99, 2 * 4)


def test_add_pose_factor_exactly_once_and_it_moves_the_estimate() -> None:
    eng = run(2.0, seed=2)
    stamps = (0.8, 1.6)
    before = np.linalg.solve(
        *(lambda f: (f.information, f.information_vector))(eng.pose_marginal(list(stamps)))
    )
    target = before + np.array([0.05, 0.0, 0.05, 0.0])
    lam = np.eye(4) / 0.01**2
    factor = PoseFactor(stamps, lam, lam @ target, {"factor_id": "t1"})
    n_factors = eng.graph.active_factors
    eng.add_pose_factor(factor)
    assert eng.graph.active_factors == n_factors + 1
    with pytest.raises(DuplicatePoseFactorError):
        eng.add_pose_factor(factor)
    assert eng.graph.active_factors == n_factors + 1
    pf = eng.pose_marginal(list(stamps))
    after = np.linalg.solve(pf.information, pf.information_vector)
    assert after[0] - before[0] > 0.02  # pulled towards the factor
    assert np.all(np.diag(pf.information) > 1.0 / 0.01**2)  # and more certain
    assert eng.health()["pose_factors"] == 1
