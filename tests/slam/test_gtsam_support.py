"""Shared GTSAM helpers: ledger counts, node registry, chain splits, factors, marginals."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from estimation.slam.base import SlamError
from estimation.slam.gtsam_support import InvalidPoseFactorError, IsamGraph, UpdateBatch
from estimation.slam.pose_chain import PoseChain, PoseNodeRegistry
from estimation.slam.position_factors import (
    joint_position_marginal,
    pose_factor_from_moments,
    position_covariance,
    position_information_factor,
    position_jacobian,
    position_measurement_factor,
    yaw_factor,
)

PRIOR_COV = np.diag([0.01, 0.01, 0.001])


class ArcMotion:
    """Constant (v, ω) motion with covariance growing linearly in time (test double
    of a real odometry integrator; exact arcs, so splits compose exactly)."""

    def __init__(self, v: float = 1.0, omega: float = 0.2, q=(0.02, 0.01, 0.004)) -> None:
        self.v, self.omega, self.q = v, omega, np.asarray(q)
        self.end = 100.0

    def covers(self, stamp: float) -> bool:
        return stamp <= self.end

    def relative(self, t0: float, t1: float):
        dt = t1 - t0
        return gtsam.Pose2.Expmap(np.array([self.v * dt, 0.0, self.omega * dt])), np.diag(
            self.q * dt
        )


def _chain(stamps=(0.0, 1.0, 2.0, 3.0)) -> tuple[IsamGraph, PoseChain]:
    graph = IsamGraph()
    chain = PoseChain(graph, "pose2", ArcMotion())
    batch = UpdateBatch()
    chain.start(stamps[0], gtsam.Pose2(), PRIOR_COV, batch)
    for t in stamps[1:]:
        chain.ensure_node(t, batch)
    graph.commit(batch)
    return graph, chain


def test_registry_finds_within_tolerance_and_brackets() -> None:
    reg = PoseNodeRegistry(stamp_tolerance=1e-3)
    k2 = reg.add(2.0)
    k1 = reg.add(1.0)
    assert reg.stamps == (1.0, 2.0) and reg.keys == (k1, k2)
    assert reg.find(1.0005) == (1.0, k1)
    assert reg.find(1.5) is None
    assert reg.bracket(1.5) == (1.0, 2.0)
    assert reg.bracket(0.5) == (None, 1.0)
    with pytest.raises(SlamError):
        reg.add(2.0002)


def test_ledger_counts_match_isam_after_n_updates() -> None:
    graph, chain = _chain()
    for t in np.arange(4.0, 24.0):
        batch = UpdateBatch()
        key = chain.ensure_node(float(t), batch)
        batch.add(position_measurement_factor(key, "pose2", [0.0, 0.0], np.eye(2) * 1e4))
        graph.commit(batch)
    # prior + 3 motion, then per update 1 motion + 1 position factor.
    assert graph.updates == 21
    assert graph.active_factors == 4 + 2 * 20
    assert graph.graph_factor_count() == graph.active_factors


def test_split_removes_old_motion_factor_and_matches_a_batch_graph() -> None:
    graph, chain = _chain()
    before = graph.active_factors
    batch = UpdateBatch()
    key = chain.ensure_node(1.4, batch)
    graph.commit(batch)
    assert graph.factors_removed == 1 and graph.active_factors == before + 1
    assert graph.graph_factor_count() == graph.active_factors
    assert chain.registry.stamps == (0.0, 1.0, 1.4, 2.0, 3.0)
    # The same factors built directly in batch form give the same joint marginal.
    motion = ArcMotion()
    stamps = chain.registry.stamps
    g = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    keys = [chain.registry.key(s) for s in stamps]
    g.add(gtsam.PriorFactorPose2(keys[0], gtsam.Pose2(), gtsam.noiseModel.Gaussian.Covariance(
        PRIOR_COV)))
    pose = gtsam.Pose2()
    values.insert(keys[0], pose)
    for i in range(1, len(stamps)):
        t0, t1, k0, k1 = stamps[i - 1], stamps[i], keys[i - 1], keys[i]
        delta, cov = motion.relative(t0, t1)
        g.add(gtsam.BetweenFactorPose2(k0, k1, delta, gtsam.noiseModel.Gaussian.Covariance(cov)))
        pose = pose.compose(delta)
        values.insert(k1, pose)
    marginals = gtsam.Marginals(g, values)
    np.testing.assert_allclose(
        graph.isam.marginalCovariance(key), marginals.marginalCovariance(key), atol=1e-9
    )
    np.testing.assert_allclose(
        graph.pose(key, "pose2").translation(), values.atPose2(key).translation(), atol=1e-9
    )


def test_two_splits_in_one_batch_and_stamps_outside_the_chain() -> None:
    graph, chain = _chain()
    batch = UpdateBatch()
    chain.ensure_node(1.2, batch)
    chain.ensure_node(1.7, batch)  # splits the still pending (1.2, 2.0) factor
    graph.commit(batch)
    assert graph.graph_factor_count() == graph.active_factors == 4 + 2
    with pytest.raises(SlamError):
        chain.ensure_node(-1.0, UpdateBatch())
    with pytest.raises(SlamError):
        chain.ensure_node(500.0, UpdateBatch())


@pytest.mark.parametrize("kind", ["pose2", "pose3"])
def test_position_jacobian_matches_finite_differences(kind: str) -> None:
    if kind == "pose2":
        pose = gtsam.Pose2(1.0, -2.0, 0.7)
        dim = 3
    else:
        pose = gtsam.Pose3(gtsam.Rot3.RzRyRx(0.1, -0.2, 0.9), np.array([1.0, 2.0, 3.0]))
        dim = 6
    J = position_jacobian(pose)
    eps = 1e-6
    numeric = np.zeros((2, dim))
    for i in range(dim):
        xi = np.zeros(dim)
        xi[i] = eps
        numeric[:, i] = (
            np.asarray(pose.retract(xi).translation())[:2]
            - np.asarray(pose.retract(-xi).translation())[:2]
        ) / (2 * eps)
    np.testing.assert_allclose(J, numeric, atol=1e-6)


def test_position_covariance_rotates_body_tangent_into_world() -> None:
    pose = gtsam.Pose2(0.0, 0.0, np.pi / 2)
    cov = position_covariance(pose, np.diag([4.0, 1.0, 0.1]))
    np.testing.assert_allclose(cov, np.diag([1.0, 4.0]), atol=1e-12)
    pose3 = gtsam.Pose3(gtsam.Rot3.Rz(np.pi / 2), np.zeros(3))
    cov3 = position_covariance(pose3, np.diag([0.1, 0.1, 0.1, 4.0, 1.0, 9.0]))
    np.testing.assert_allclose(cov3, np.diag([1.0, 4.0]), atol=1e-12)


def test_joint_marginal_blocks_match_single_marginals_and_marginals_class() -> None:
    graph, chain = _chain()
    keys = [chain.registry.key(s) for s in (3.0, 1.0, 2.0)]
    mean, cov = joint_position_marginal(graph, keys, "pose2")
    assert cov.shape == (6, 6)
    for i, k in enumerate(keys):
        single = position_covariance(graph.pose(k, "pose2"), graph.isam.marginalCovariance(k))
        np.testing.assert_allclose(cov[2 * i : 2 * i + 2, 2 * i : 2 * i + 2], single, atol=1e-9)
        np.testing.assert_allclose(mean[2 * i : 2 * i + 2], graph.pose(k, "pose2").translation())
    marginals = gtsam.Marginals(graph.isam.getFactorsUnsafe(), graph.isam.calculateEstimate())
    cross = marginals.jointMarginalCovariance(gtsam.KeyVector([keys[0], keys[1]])).at(
        keys[0], keys[1]
    )
    J0 = position_jacobian(graph.pose(keys[0], "pose2"))
    J1 = position_jacobian(graph.pose(keys[1], "pose2"))
    np.testing.assert_allclose(cov[0:2, 2:4], J0 @ cross @ J1.T, atol=1e-6)
    with pytest.raises(SlamError):
        joint_position_marginal(graph, [keys[0], keys[0]], "pose2")


@pytest.mark.parametrize("kind", ["pose2", "pose3"])
def test_position_factor_adds_exactly_its_information_to_the_marginal(kind: str) -> None:
    graph = IsamGraph()
    batch = UpdateBatch()
    keys = [1, 2]
    if kind == "pose2":
        poses = [gtsam.Pose2(0.0, 0.0, 0.3), gtsam.Pose2(1.0, 0.5, -1.0)]
        noise = gtsam.noiseModel.Diagonal.Sigmas([0.5, 0.3, 0.1])
        for k, p in zip(keys, poses, strict=True):
            batch.add(gtsam.PriorFactorPose2(k, p, noise))
    else:
        poses = [gtsam.Pose3(gtsam.Rot3.Rz(0.3), np.zeros(3)),
                 gtsam.Pose3(gtsam.Rot3.Rz(-1.0), np.array([1.0, 0.5, 0.0]))]
        noise = gtsam.noiseModel.Diagonal.Sigmas([0.01, 0.01, 0.1, 0.5, 0.3, 0.2])
        for k, p in zip(keys, poses, strict=True):
            batch.add(gtsam.PriorFactorPose3(k, p, noise))
    for k, p in zip(keys, poses, strict=True):
        batch.values.insert(k, p)
    graph.commit(batch)
    mean0, cov0 = joint_position_marginal(graph, keys, kind)
    lam_f = np.array([[2.0, 0.3, -0.5, 0.0], [0.3, 1.0, 0.0, 0.2],
                      [-0.5, 0.0, 3.0, 0.1], [0.0, 0.2, 0.1, 1.5]])
    eta_f = lam_f @ mean0  # consistent with the current mean: the estimate stays put
    batch.add(position_information_factor(keys, kind, lam_f, eta_f))
    graph.commit(batch)
    mean1, cov1 = joint_position_marginal(graph, keys, kind)
    np.testing.assert_allclose(mean1, mean0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.inv(cov1), np.linalg.inv(cov0) + lam_f, atol=1e-6)


def test_rank_deficient_factor_is_accepted_and_bad_ones_are_typed_errors() -> None:
    lam = np.diag([1.0, 0.0])
    factor = position_information_factor([7], "pose2", lam, [2.0, 0.0])
    assert factor.dim() == 1
    with pytest.raises(InvalidPoseFactorError):
        position_information_factor([7], "pose2", np.diag([1.0, -1.0]), [0.0, 0.0])
    with pytest.raises(InvalidPoseFactorError):
        position_information_factor([7], "pose2", np.eye(3), np.zeros(3))
    with pytest.raises(InvalidPoseFactorError):
        position_information_factor([7], "pose2", np.eye(2) * np.nan, np.zeros(2))
    with pytest.raises(InvalidPoseFactorError):
        position_measurement_factor(7, "pose2", [0.0, 0.0], np.diag([1.0, -1.0]))
    with pytest.raises(InvalidPoseFactorError):
        yaw_factor(7, 0.0, 0.0)


def test_yaw_factor_wraps_and_pulls_heading() -> None:
    graph = IsamGraph()
    batch = UpdateBatch()
    batch.add(gtsam.PriorFactorPose2(1, gtsam.Pose2(0, 0, 3.1),
                                     gtsam.noiseModel.Diagonal.Sigmas([0.1, 0.1, 1.0])))
    batch.add(yaw_factor(1, -3.1, 0.01))
    batch.values.insert(1, gtsam.Pose2(0, 0, 3.1))
    graph.commit(batch)
    graph.isam.update()
    theta = graph.pose(1, "pose2").theta()
    assert abs(np.arctan2(np.sin(theta + 3.1), np.cos(theta + 3.1))) < 1e-3


def test_pose_factor_from_moments_is_canonical() -> None:
    cov = np.array([[2.0, 0.5], [0.5, 1.0]])
    f = pose_factor_from_moments([1.0], [3.0, -1.0], cov, {"engine": "x"})
    np.testing.assert_allclose(f.information @ cov, np.eye(2), atol=1e-12)
    np.testing.assert_allclose(np.linalg.solve(f.information, f.information_vector), [3, -1])
    with pytest.raises(SlamError):
        pose_factor_from_moments([1.0], [0.0, 0.0], -np.eye(2))


@pytest.mark.parametrize("kind", ["pose2", "pose3"])
def test_position_measurement_is_native_exact_and_carries_no_height(kind: str) -> None:
    """The GPS factor's error over the world XY is (p − z)ᵀR⁻¹(p − z) at any pose; on a
    Pose3 the height carries at most 1e-8 of the horizontal information; it pickles
    and rekeys (the reference decodes robots in worker processes and moves keys)."""
    import pickle

    R = np.array([[0.3, 0.05], [0.05, 0.2]])
    z = np.array([4.0, -2.0])
    factor = position_measurement_factor(7, kind, z, R)
    assert not isinstance(factor, gtsam.CustomFactor)
    values = gtsam.Values()
    if kind == "pose2":
        values.insert(7, gtsam.Pose2(4.5, -1.0, 2.0))
    else:
        values.insert(7, gtsam.Pose3(gtsam.Rot3.RzRyRx(0.1, -0.2, 2.0), gtsam.Point3(4.5, -1.0, 9)))
    p = np.asarray(values.atPose2(7).translation() if kind == "pose2"
                   else values.atPose3(7).translation())[:2]  # fmt: skip
    expected = 0.5 * (p - z) @ np.linalg.solve(R, p - z)
    assert factor.error(values) == pytest.approx(expected, rel=1e-6)
    if kind == "pose3":  # 100 m of height costs less than 2 cm along the weakest XY axis
        pose = values.atPose3(7)
        higher = gtsam.Values()
        higher.insert(7, gtsam.Pose3(pose.rotation(), pose.translation() + np.array([0, 0, 100.0])))
        weakest = float(np.linalg.eigvalsh(R).max())
        assert abs(factor.error(higher) - factor.error(values)) < 0.5 * 0.02**2 / weakest
    assert pickle.loads(pickle.dumps(factor)).error(values) == pytest.approx(factor.error(values))
    assert list(factor.rekey([9]).keys()) == [9]


def test_root_keys_change_the_elimination_order_not_the_marginal() -> None:
    """``commit(batch, root_keys, recent_keys)`` re-eliminates the keys into the root
    clique, the recent states after all older ones; the estimate and their joint
    marginal are those of a plain commit. (With the engines' relinearization threshold
    they differ by iSAM2's own approximation, which depends on the elimination order:
    relinearizing everything here takes it out.) Recent keys the graph does not hold
    yet are left out of the ordering instead of making iSAM2 refuse the update."""
    params = gtsam.ISAM2Params()
    params.setRelinearizeThreshold(0.0)
    graphs = [IsamGraph(params) for _ in range(3)]
    odo = gtsam.noiseModel.Diagonal.Sigmas([0.05, 0.02, 0.01])
    keys = [3, 12, 21]
    for variant, graph in enumerate(graphs):
        batch = UpdateBatch()
        prior = gtsam.noiseModel.Isotropic.Sigma(3, 0.1)
        batch.add(gtsam.PriorFactorPose2(0, gtsam.Pose2(), prior))
        batch.values.insert(0, gtsam.Pose2())
        for k in range(1, 30):
            batch.add(gtsam.BetweenFactorPose2(k - 1, k, gtsam.Pose2(1.0, 0.0, 0.05), odo))
            batch.values.insert(k, gtsam.Pose2(float(k), 0.1 * k, 0.05 * k))
            if k % 5 == 0:
                batch.add(position_measurement_factor(k, "pose2", [float(k), 0.0], np.eye(2)))
            last = k == 29
            root = keys if variant and last else ()
            recent = [*range(3, 30), 999] if variant == 2 and last else ()  # 999: unknown
            graph.commit(batch, root, recent)
        if variant:
            assert graph.reeliminated > 5  # the root commit re-eliminated the root keys
    mean_a, cov_a = joint_position_marginal(graphs[0], keys, "pose2")
    for graph in graphs[1:]:
        mean_b, cov_b = joint_position_marginal(graph, keys, "pose2")
        np.testing.assert_allclose(mean_b, mean_a, atol=1e-9)
        np.testing.assert_allclose(cov_b, cov_a, atol=1e-9)


def _keys_above(dot: str) -> dict[int, set[int]]:
    """For each key, the keys of the cliques above its own in iSAM2's Bayes tree (up to
    the root), from ``ISAM2.dot()`` (``id[label="frontals : separator"];`` and
    ``parent->child`` lines)."""
    frontals: dict[str, list[int]] = {}
    parent: dict[str, str] = {}
    for line in dot.splitlines():
        if "[label=" in line:
            node, label = line.split("[label=", 1)
            keys = label.strip('"];').split(":")[0]
            frontals[node.strip()] = [int(k) for k in keys.split(",")]
        elif "->" in line:
            a, b = line.strip().rstrip(";").split("->")
            parent[b.strip()] = a.strip()

    def above(node: str) -> set[int]:
        return set() if node not in parent else set(frontals[parent[node]]) | above(parent[node])

    return {key: above(node) for node, keys in frontals.items() for key in keys}


def test_a_root_commit_puts_the_root_keys_above_every_older_state() -> None:
    """An incremental root commit (a 200-pose chain: iSAM2 re-eliminates only the top)
    eliminates the root keys last and the states before the recent window first: no
    recent state (root keys included) has an older state above it. (iSAM2 merges
    cliques, so other recent states may share the root with the root keys.) Group
    numbers stay consecutive when a group is empty (here: no new key in the batch)."""
    graph = IsamGraph(gtsam.ISAM2Params())
    odo = gtsam.noiseModel.Diagonal.Sigmas([0.05, 0.02, 0.01])
    batch = UpdateBatch()
    batch.add(gtsam.PriorFactorPose2(0, gtsam.Pose2(), gtsam.noiseModel.Isotropic.Sigma(3, 0.1)))
    batch.values.insert(0, gtsam.Pose2())
    for k in range(1, 200):
        batch.add(gtsam.BetweenFactorPose2(k - 1, k, gtsam.Pose2(1.0, 0.0, 0.01), odo))
        batch.values.insert(k, gtsam.Pose2(float(k), 0.0, 0.01 * k))
        if k % 10 == 0:
            batch.add(position_measurement_factor(k, "pose2", [float(k), 0.0], np.eye(2)))
        graph.commit(batch)
    root, recent = [150, 170, 190], range(150, 200)
    batch.add(position_measurement_factor(195, "pose2", [195.0, 0.0], np.eye(2)))
    graph.commit(batch, root, recent)
    assert 0 < graph.reeliminated < 200  # incremental, not a full reorder
    above = _keys_above(graph.isam.dot())
    assert not above[190]  # the newest root key is in the root clique
    assert all(min(above[k], default=150) >= 150 for k in recent)  # no older state above


def test_a_root_commit_with_empty_groups_on_a_small_graph() -> None:
    """Three poses, a root commit of the first and last with no new key and no recent
    keys: iSAM2 reorders the whole graph and refuses non-consecutive group numbers."""
    graph, batch = IsamGraph(), UpdateBatch()
    noise = gtsam.noiseModel.Isotropic.Sigma(3, 0.1)
    batch.add(gtsam.PriorFactorPose2(0, gtsam.Pose2(), noise))
    batch.values.insert(0, gtsam.Pose2())
    for k in (1, 2):
        batch.add(gtsam.BetweenFactorPose2(k - 1, k, gtsam.Pose2(1.0, 0.0, 0.0), noise))
        batch.values.insert(k, gtsam.Pose2(float(k), 0.0, 0.0))
    graph.commit(batch)
    batch.add(gtsam.PriorFactorPose2(1, gtsam.Pose2(1.0, 0.0, 0.0), noise))
    graph.commit(batch, [0, 2])
    assert graph.reeliminated == 3
