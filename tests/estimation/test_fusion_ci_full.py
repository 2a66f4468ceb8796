"""Full-joint CI ("ci_full", estimation/fusion/ci_full.py): structure and provable consistency."""

import numpy as np
import pytest
import scipy.linalg

from estimation.fusion import fuse_ci_message, prepare_ci_message
from estimation.fusion.ci_full import ci_full_weight, fuse_ci_full_message
from estimation.fusion.messages import MessageKind, MessageRoutingError
from estimation.gaussian import InfoGaussian
from estimation.scenarios.definitions import two_targets_two_robots
from estimation.scenarios.fleet import Fleet
from estimation.scenarios.truth import generate_truth

BLOCKS = [("S1", 2), ("T1", 4), ("X", 2)]


def random_joint(seed: int, scale: float = 1.0) -> InfoGaussian:
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(8, 8))
    return InfoGaussian(BLOCKS, scale * (a @ a.T + 2 * np.eye(8)), rng.normal(size=8))


def test_structure_local_conditional_deflated_common_marginal_is_ci() -> None:
    mine, theirs = random_joint(2), random_joint(3, scale=4.0)
    msg = prepare_ci_message(theirs, ["T1"], sender="r1", recipient="r0", seq=0)
    fused, omega = fuse_ci_full_message(mine, msg, ["T1"], receiver="r0")
    assert 0.0 < omega < 1.0  # an informative message is used
    local = ["S1", "X"]
    assert np.allclose(fused.information_block(local), omega * mine.information_block(local),
                       rtol=1e-12, atol=0)
    assert np.allclose(fused.information_block(local, ["T1"]),
                       omega * mine.information_block(local, ["T1"]), rtol=1e-12, atol=0)
    a, b = mine.marginal(["T1"]).information, theirs.marginal(["T1"]).information
    assert np.max(np.abs(fused.marginal(["T1"]).information
                         - (omega * a + (1 - omega) * b))) <= 1e-9 * np.abs(b).max()
    # the local conditional mean E[L | C = c] is kept for any c
    c = np.array([0.3, -1.0, 2.0, 0.5])
    before = mine.condition({"T1": c}).mean()
    after = fused.condition({"T1": c}).mean()
    assert np.max(np.abs(before - after)) <= 1e-9
    # ω maximises log det of the fused joint (grid check to the search tolerance)
    grid = np.linspace(1e-3, 1.0, 3000)
    values = [np.linalg.slogdet(w * mine.information + (1 - w) * _padded(b))[1] for w in grid]
    assert abs(grid[int(np.argmax(values))] - omega) <= 2e-3
    assert ci_full_weight(a, b, 4) == omega


def _padded(lam_c: np.ndarray) -> np.ndarray:
    out = np.zeros((8, 8))
    out[2:6, 2:6] = lam_c  # T1 sits at indices 2..5 in BLOCKS order
    return out


def test_identical_information_keeps_the_joint() -> None:
    joint = random_joint(1)
    msg = prepare_ci_message(joint, ["T1"], sender="r1", recipient="r0", seq=0)
    fused, omega = fuse_ci_full_message(joint, msg, ["T1"], receiver="r0")
    assert omega == 1.0
    assert fused.max_abs_difference(joint) == 0.0


def test_wrong_kind_or_routing_rejected_and_joint_untouched() -> None:
    joint = random_joint(1)
    msg = prepare_ci_message(random_joint(2), ["T1"], sender="r1", recipient="r0", seq=0)
    copy = InfoGaussian(joint.blocks, joint.information.copy(), joint.information_vector.copy())
    with pytest.raises(MessageRoutingError):
        fuse_ci_full_message(joint, msg, ["T1"], receiver="r2")
    bad = type(msg)(msg.sender, msg.recipient, msg.seq, msg.epoch, MessageKind.HS_CF,
                    msg.blocks, msg.upper, msg.vector)
    with pytest.raises(MessageRoutingError):
        fuse_ci_full_message(joint, bad, ["T1"], receiver="r0")
    assert joint.max_abs_difference(copy) == 0.0


def _fused_error_cov(rule, lam_i, lam_c, cross) -> tuple[np.ndarray, np.ndarray]:
    """Exact error covariance of a fusion rule for errors with the given cross-covariance.

    e_i ~ cov Λ_i⁻¹ (whole state), e_j ~ cov (Λ̄_C^j)⁻¹ (common only), E[e_i e_jᵀ] = cross.
    Returns (claimed covariance Λ_f⁻¹, true covariance of the fused error).
    """
    mine = InfoGaussian(BLOCKS, lam_i, np.zeros(8))
    theirs = InfoGaussian([("T1", 4)], lam_c, np.zeros(4))
    msg = prepare_ci_message(theirs, ["T1"], sender="r1", recipient="r0", seq=0)
    fused, _ = rule(mine, msg, ["T1"], receiver="r0")
    lam_f = fused.information
    # the fused mean is linear in (x̂_i, x̂_j): x_f = Λ_f⁻¹(A x̂_i + B x̂_j), read off η
    A = np.linalg.solve(lam_f, _eta_map(rule, mine, theirs, "mine"))
    B = np.linalg.solve(lam_f, _eta_map(rule, mine, theirs, "theirs"))
    joint_cov = np.block([[np.linalg.inv(lam_i), cross], [cross.T, np.linalg.inv(lam_c)]])
    K = np.hstack([A, B])
    return np.linalg.inv(lam_f), K @ joint_cov @ K.T


def _eta_map(rule, mine, theirs, which) -> np.ndarray:
    """d η_f / d x̂ of one input: columns are the fused η for unit-mean inputs."""
    cols = []
    n = 8 if which == "mine" else 4
    for c in range(n):
        x = np.zeros(n)
        x[c] = 1.0
        if which == "mine":
            m = InfoGaussian(BLOCKS, mine.information, mine.information @ x)
            t = InfoGaussian(theirs.blocks, theirs.information, np.zeros(4))
        else:
            m = InfoGaussian(BLOCKS, mine.information, np.zeros(8))
            t = InfoGaussian(theirs.blocks, theirs.information, theirs.information @ x)
        msg = prepare_ci_message(t, ["T1"], sender="r1", recipient="r0", seq=0)
        cols.append(rule(m, msg, ["T1"], receiver="r0")[0].information_vector)
    return np.column_stack(cols)


def _cross_covariances(lam_i, lam_c, rng):
    """Valid cross-covariances L_i C L_cᵀ with ‖C‖ ≤ 1: none, random, fully correlated."""
    Pi, Pc = np.linalg.inv(lam_i), np.linalg.inv(lam_c)
    Li, Lc = np.linalg.cholesky(Pi), np.linalg.cholesky(Pc)
    out = [np.zeros((8, 4))]
    for i in range(20):
        q, _ = np.linalg.qr(rng.normal(size=(8, 8)))
        out.append(Li @ q[:, :4] @ Lc.T * (1.0 if i % 2 else rng.uniform(0.3, 1.0)))
    return out


def test_ci_full_is_consistent_for_any_cross_correlation_hs_ci_is_not() -> None:
    rng = np.random.default_rng(7)
    worst_full, worst_hs = np.inf, np.inf
    for seed in range(6):
        lam_i = random_joint(10 + seed).information
        lam_c = random_joint(20 + seed, scale=3.0).marginal(["T1"]).information
        for cross in _cross_covariances(lam_i, lam_c, rng):
            claimed, true = _fused_error_cov(fuse_ci_full_message, lam_i, lam_c, cross)
            worst_full = min(worst_full, np.linalg.eigvalsh(claimed - true).min())
            claimed, true = _fused_error_cov(fuse_ci_message, lam_i, lam_c, cross)
            worst_hs = min(worst_hs, np.linalg.eigvalsh(claimed - true).min())
    assert worst_full >= -1e-9  # Λ_f⁻¹ ⪰ E[e_f e_fᵀ] in every case (module docstring proof)
    assert worst_hs < -1e-3  # HS-CI's claimed covariance is too small for some correlations


def test_ci_full_never_claims_less_than_centralized_hs_ci_does_on_2t_2a() -> None:
    """P_ddf ⪰ P_cent is necessary for consistency (the centralized filter is MMSE)."""
    sc = two_targets_two_robots()
    gaps = {}
    for mode in ("ci_full", "hs_ci"):
        rng = np.random.default_rng(0)
        truth = generate_truth(sc, 30, rng)
        fleet = Fleet(sc, mode)
        worst = np.inf
        for _ in range(30):
            fleet.step(truth, rng)
            for node in fleet.nodes.values():
                names = list(node.joint.names)
                P_c = fleet.central.moments(names)[1]
                worst = min(worst, scipy.linalg.eigvalsh(node.joint.covariance() - P_c).min())
        gaps[mode] = worst
    assert gaps["ci_full"] >= -1e-9
    assert gaps["hs_ci"] < -1e-3  # -0.0034 (r0, k = 19): provably overconfident


@pytest.mark.parametrize("scale", [0.5, 1.0, 1.5, 2.0, 4.0, 10.0])
def test_fuses_exactly_when_the_neighbour_trace_test_passes(scale) -> None:
    """ω* < 1 ⇔ tr((Λ̄_C^i)⁻¹ Λ̄_C^j) > n (concavity; module docstring)."""
    mine = random_joint(4)
    a = mine.marginal(["T1"]).information
    b = scale * random_joint(5).marginal(["T1"]).information
    omega = ci_full_weight(a, b, mine.dim - 4)
    gain = float(np.trace(np.linalg.solve(a, b)))
    if abs(gain - mine.dim) > 0.05 * mine.dim:  # away from the boundary case
        assert (omega < 1.0) == (gain > mine.dim)
