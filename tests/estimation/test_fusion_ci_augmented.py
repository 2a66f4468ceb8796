"""HS-CI over the common targets' trajectories ("hs_ci_augmented", estimation/fusion/hs_ci.py).

Why the paper's HS-CI is not provably consistent (filtering folds what a robot took
from its neighbours into its local block: the end robots of the 5T_3A chain adopt the
middle robot's marginal at k = 0 and blend with it after), and the structural step of
the argument that the augmented state removes it: every robot's local rows stay those of
its own unfused filter.
"""

import numpy as np
import pytest
import scipy.linalg

from estimation.fusion import fuse_ci_message, prepare_ci_message
from estimation.fusion.hs_ci import ci_weight, ci_weights, fuse_ci_messages
from estimation.fusion.messages import MessageRoutingError
from estimation.gaussian import InfoGaussian
from estimation.scenarios.definitions import cycle3, five_targets_chain, two_targets_two_robots
from estimation.scenarios.fleet import Fleet
from estimation.scenarios.truth import generate_truth


def run_fleet(fleet: Fleet, steps: int, seed: int = 0) -> Fleet:
    rng = np.random.default_rng(seed)
    truth = generate_truth(fleet.scenario, steps, rng)
    for _ in range(steps):
        fleet.step(truth, rng)
    return fleet


class Unfused(Fleet):
    """The same robots and measurements with no exchange: each robot's own filter."""

    def exchange(self, rng=None):
        self.messages = []
        return []


def test_chain_weights_end_points_first_then_one_half() -> None:
    """The 5T_3A chain's weights (covariances only: any seed). At k = 0 the end robots
    adopt the middle robot's marginal (ω* = 0) and it keeps its own (ω* = 1): the
    determinant tells them apart. From then on (k ≥ 1 for the ends, k ≥ 2 at the
    middle) the marginals are equally informative to within the flat zone and every
    robot blends with ω = ½ (estimation/fusion/hs_ci.py ``ci_weight``)."""
    fleet = run_fleet(Fleet(five_targets_chain(), "hs_ci"), 20)
    for end in ("r0", "r2"):
        assert fleet.nodes[end].omegas[0] <= 1e-3
        assert set(fleet.nodes[end].omegas[1:]) == {0.5}
    middle = fleet.nodes["r1"].omegas  # two messages per step: from r0 and from r2
    assert min(middle[:2]) >= 1 - 1e-3
    assert set(middle[4:]) == {0.5}


@pytest.mark.parametrize(
    ("scenario", "fusing"),
    [
        (five_targets_chain, {"r0", "r2"}),  # the middle robot keeps its own (ω = 1)
        (two_targets_two_robots, {"r0", "r1"}),
        (cycle3, {"r0", "r1", "r2"}),
    ],
)
def test_local_rows_are_the_robots_own_unfused_filter(scenario, fusing) -> None:
    """Step 1 of the argument: Λ and η rows of the local variables L (every variable that
    is not a common target or a kept past state of one) equal those of the robot's own
    filter, fed the same measurements, to 1e-9 relative. A robot that gave a message
    weight at some exchange (ω < 1) has a different common block (on the cycle, where
    every robot's common marginal has the same information matrix, only η differs); one
    that never did is its own filter altogether."""
    sc = scenario()
    fused = run_fleet(Fleet(sc, "hs_ci_augmented"), 12)
    alone = run_fleet(Unfused(sc, "hs_ci_augmented"), 12)
    assert sum(len(n.omegas) for n in fused.nodes.values()) == 12 * 2 * len(sc.edges)
    assert {n for n, node in fused.nodes.items() if min(node.omegas) < 1 - 1e-9} == fusing
    for name, node in fused.nodes.items():
        shared = fused.shared(name)
        names = list(node.joint.names)
        local = [n for n in names if n.split("@", 1)[0] not in shared]
        assert local and len(local) < len(names)
        mine = node.joint.reorder(names)
        own = alone.nodes[name].joint.reorder(names)
        rows = mine.indices(local)
        scale, eta = np.abs(own.information).max(), np.abs(own.information_vector).max()
        assert np.abs(mine.information[rows] - own.information[rows]).max() <= 1e-9 * scale
        assert np.allclose(mine.information_vector[rows], own.information_vector[rows],
                           rtol=1e-9, atol=1e-9 * eta)
        moved = np.abs(mine.information_vector - own.information_vector).max()
        assert bool(moved > 1e-6 * eta) is (name in fusing)


@pytest.mark.parametrize("scenario", [two_targets_two_robots, five_targets_chain])
def test_never_claims_less_than_the_centralized_covariance(scenario) -> None:
    """P_ddf ⪰ P_cent at every step (necessary for consistency; hs_ci breaks it on
    2T_2A: test_fusion_ci_full.py)."""
    fleet = Fleet(scenario(), "hs_ci_augmented")
    rng = np.random.default_rng(0)
    truth = generate_truth(fleet.scenario, 25, rng)
    worst = np.inf
    for _ in range(25):
        fleet.step(truth, rng)
        for node in fleet.nodes.values():
            names = [n for n, _ in node.spec.blocks]
            gap = node.joint.marginal(names).covariance() - fleet.central.moments(names)[1]
            worst = min(worst, scipy.linalg.eigvalsh(gap).min())
    assert worst >= -1e-9



def test_filtered_hs_ci_changes_the_local_rows() -> None:
    """The hazard itself: with past states filtered out, what a robot took from its
    neighbours reaches its local rows: every robot of the chain, since each gives a
    message weight (``ω < 1``) at some exchange."""
    sc = five_targets_chain()
    fused = run_fleet(Fleet(sc, "hs_ci"), 12)
    alone = run_fleet(Unfused(sc, "hs_ci"), 12)
    for name, node in fused.nodes.items():
        names = list(node.joint.names)
        rows = node.joint.indices([n for n in names if n not in fused.shared(name)])
        own = alone.nodes[name].joint.reorder(names)
        diff = np.abs(node.joint.reorder(names).information[rows] - own.information[rows])
        assert diff.max() / np.abs(own.information).max() > 1e-5, name  # 5e-5 at the middle


def _joint(seed: int, blocks, scale: float = 1.0) -> InfoGaussian:
    rng = np.random.default_rng(seed)
    n = sum(d for _, d in blocks)
    a = rng.normal(size=(n, n))
    return InfoGaussian(blocks, scale * (a @ a.T + 2 * np.eye(n)), rng.normal(size=n))


MIDDLE = [("L", 2), ("A", 4), ("B", 4)]  # a middle robot: A shared with one neighbour, B


def test_one_message_is_the_pairwise_rule() -> None:
    """§7 step 3 with the scalar ω of §7 step 2, written out (check 10's structure)."""
    mine, theirs = _joint(1, MIDDLE), _joint(3, [("A", 4)])  # ω* = 0.557: both count
    msg = prepare_ci_message(theirs, ["A"], sender="n1", recipient="me", seq=0)
    joint, weights = fuse_ci_messages(mine, [msg], [["A"]], receiver="me")
    a, b = mine.marginal(["A"]).information, theirs.information
    omega = ci_weight(a, b)
    assert weights.tolist() == [omega, 1.0 - omega] and 0.0 < omega < 1.0
    expected = mine.information.copy()
    idx = mine.indices(["A"])
    expected[np.ix_(idx, idx)] += (omega - 1.0) * a + (1.0 - omega) * b
    assert np.abs(joint.information - expected).max() <= 1e-9 * np.abs(expected).max()
    assert fuse_ci_message(mine, msg, ["A"], receiver="me")[1] == omega
    with pytest.raises(MessageRoutingError):
        fuse_ci_message(mine, msg, ["A"], receiver="me", sender="someone else")


def test_messages_fused_together_touch_only_the_shared_block() -> None:
    mine = _joint(3, MIDDLE)
    msgs = [
        prepare_ci_message(_joint(4, [("A", 4)], 20.0), ["A"], sender="n1", recipient="me", seq=0),
        prepare_ci_message(_joint(5, [("B", 4)], 20.0), ["B"], sender="n2", recipient="me", seq=0),
    ]
    fused, w = fuse_ci_messages(mine, msgs, [["A"], ["B"]], receiver="me")
    assert len(w) == 3 and np.all(w >= 0) and w.sum() == pytest.approx(1.0)
    assert w[0] < 1  # informative neighbours are used
    assert np.allclose(fused.information_block(["L"]), mine.information_block(["L"]))
    assert np.allclose(fused.information_block(["L"], ["A", "B"]),
                       mine.information_block(["L"], ["A", "B"]))
    expected = w[0] * mine.marginal(["A", "B"]).information
    expected[:4, :4] += w[1] * msgs[0].to_gaussian().information
    expected[4:, 4:] += w[2] * msgs[1].to_gaussian().information
    assert np.allclose(fused.marginal(["A", "B"]).information, expected, rtol=1e-9)
    # a malformed message leaves nothing half-fused: the whole round is refused
    bad = prepare_ci_message(_joint(6, [("B", 4)]), ["B"], sender="n2", recipient="other", seq=0)
    with pytest.raises(MessageRoutingError):
        fuse_ci_messages(mine, [msgs[0], bad], [["A"], ["B"]], receiver="me")


def test_multi_input_ci_is_consistent_for_any_correlation() -> None:
    """e_f = Λ_f⁻¹ Σ ωᵢ Eᵢ Λᵢ eᵢ for inputs with E[eᵢeᵢᵀ] = Λᵢ⁻¹ and arbitrary cross
    covariances (eᵢ = chol(Λᵢ⁻¹) Uᵢ z, z ~ N(0, I₈), each Uᵢ the first rows of its own
    random orthogonal matrix): E[e_f e_fᵀ] ⪯ Λ_f⁻¹ with the CI weights, while adding
    the three informations (weights 1) claims too little for some correlations."""
    rng = np.random.default_rng(11)
    pads = [np.eye(8), np.eye(8)[:, :4], np.eye(8)[:, 4:]]  # E_i: (A, B), A, B

    def gap(weights, inputs, us) -> float:
        lam_f = sum(w * E @ lam @ E.T for w, E, lam in zip(weights, pads, inputs, strict=True))
        P_f = np.linalg.inv(lam_f)
        gain = sum(
            w * E @ lam @ np.linalg.cholesky(np.linalg.inv(lam)) @ U
            for w, E, lam, U in zip(weights, pads, inputs, us, strict=True)
        )
        return float(np.linalg.eigvalsh(P_f - P_f @ gain @ gain.T @ P_f).min())

    worst_ci, worst_sum = np.inf, np.inf
    for seed in range(8):
        inputs = [
            _joint(20 + seed, MIDDLE[1:]).information,
            _joint(40 + seed, [("A", 4)], 5.0).information,
            _joint(60 + seed, [("B", 4)], 5.0).information,
        ]
        w = ci_weights([E @ lam @ E.T for E, lam in zip(pads, inputs, strict=True)])
        for _ in range(10):
            us = [np.linalg.qr(rng.normal(size=(8, 8)))[0][: lam.shape[0]] for lam in inputs]
            worst_ci = min(worst_ci, gap(w, inputs, us))
            worst_sum = min(worst_sum, gap(np.ones(3), inputs, us))
    assert worst_ci >= -1e-9
    assert worst_sum < -1e-3
