"""Dynamic fusion against the centralized estimator (ddf-math §12 checks 6, 7, 8, 9, 12)."""

import warnings

import numpy as np
import pytest
import scipy.linalg
from fusion_helpers import biased_joint, run_fleet

from estimation.channel import ChannelFilter
from estimation.fusion import conservative_predict, fuse_cf_message, prepare_cf_message
from estimation.gaussian import InfoGaussian
from estimation.models import ConstantVelocityModel, target_position_factor
from estimation.scenarios.definitions import (
    anchor,
    five_targets_chain,
    homogeneous_pair,
)
from estimation.scenarios.fleet import Fleet
from estimation.scenarios.montecarlo import run_monte_carlo
from estimation.scenarios.truth import generate_truth


def test_check6_homogeneous_full_rate_equals_centralized_every_step() -> None:
    errors = []

    def check(fleet):
        for r in ("r0", "r1"):
            mine = fleet.nodes[r].joint.marginal(["T1"])
            errors.append(mine.max_abs_difference(fleet.central.marginal(["T1"])))

    run_fleet(homogeneous_pair(), "hs_cf", 40, each=check)
    assert max(errors) <= 1e-9


def test_check7_heterogeneous_augmented_state_is_exact_over_30_steps() -> None:
    errors = []

    def check(fleet):
        for _r, node in fleet.nodes.items():
            names = list(node.joint.names)
            errors.append(node.joint.max_abs_difference(fleet.central.marginal(names)))

    fleet = run_fleet(anchor(), "hs_cf_augmented", 31, each=check)
    assert fleet.nodes["r0"].joint.dim == 126  # T1 at k = 0..30 plus S1
    assert max(errors) <= 1e-10


def anchor_traces(mode):
    mins, out = [], {}

    def check(fleet):
        names = list(fleet.nodes["r0"].joint.names)
        P_ddf = fleet.nodes["r0"].joint.covariance()
        P_c = fleet.central.moments(names)[1]
        mins.append(np.linalg.eigvalsh(P_ddf - P_c).min())
        out["trace"] = np.trace(fleet.nodes["r0"].joint.marginal(["T1"]).covariance())
        out["central"] = np.trace(fleet.central.moments(["T1"])[1])

    fleet = run_fleet(anchor(), mode, 60, each=check)
    return fleet, mins, out


def test_check8_plain_hs_cf_filtering_is_overconfident_deterministic_anchors() -> None:
    _, mins, out = anchor_traces("hs_cf")
    assert out["central"] == pytest.approx(3.4341, abs=1e-4)
    assert out["trace"] == pytest.approx(3.4163, abs=1e-4)
    assert out["trace"] < out["central"]
    assert mins[2] == pytest.approx(-0.586, abs=0.01)  # we get -0.593 (see report)
    assert mins[59] == pytest.approx(-0.025, abs=1e-3)


def test_check8_plain_hs_cf_monte_carlo_nees_above_bound() -> None:
    res = run_monte_carlo(anchor(), "hs_cf", runs=50, steps=100, seed=0)
    _lo, hi = res.bounds("r0")
    assert hi == pytest.approx(6.997, abs=1e-3)
    for r in ("r0", "r1"):
        mean, _above, _ = res.nees_summary(r)
        # same runs: DDF claims more certainty than the centralized estimator has;
        # paired per-run difference, significant at > 2 standard errors
        diff = (res.nees_robot[r] - res.nees_central[r]).mean(axis=1)
        assert diff.mean() > 2 * diff.std(ddof=1) / np.sqrt(res.runs)
        assert 6.0 < mean < 7.5
    assert max(res.nees_summary(r)[1] for r in ("r0", "r1")) > 0.0


def test_check9_conservative_bounds_mean_and_cf_scaling() -> None:
    model = ConstantVelocityModel()
    rng = np.random.default_rng(2)
    g = InfoGaussian.from_moments([("T1", 4), ("S1", 2)], rng.normal(size=6), np.diag(
        [100, 100, 100, 100, 10, 10.0]))
    g = g.add(target_position_factor("T1", "S1", [1.0, 2.0], np.diag([1.0, 10.0])))
    step = conservative_predict(g, ["T1"], model, {"T1"})
    lam_t, lam_s = step.true_state.information, step.approximation.information
    lam = step.cf_scale
    assert 0.5 <= lam <= 1.0
    assert np.linalg.eigvalsh(lam_t - lam * lam_s).min() >= -1e-9
    assert lam == pytest.approx(scipy.linalg.eigh(lam_t, lam_s, eigvals_only=True).min())
    assert np.max(np.abs(step.state.mean() - step.true_state.mean())) <= 1e-9
    assert np.max(np.abs(step.approximation.information[4:, :4])) == 0.0  # decoupled


def test_split_local_block_is_the_largest_the_common_factor_allows() -> None:
    """``"split"``: the local block is S(b) = Λ_LL − Λ_LC (Λ_CC − bΛ̃_C)⁻¹ Λ_CL, which no
    local block can exceed in any direction (the Schur complement of Λ_t − Λ_new over the
    common block is zero), still Λ_new ⪯ Λ_t, decoupled, mean kept; it loses information
    only in the local directions coupled to the commons (rank ≤ n_C = 4 of n_L = 6) and
    holds at least what one scalar a on Λ̄_L would at the same b."""
    model = ConstantVelocityModel()
    g = biased_joint(7)
    step = conservative_predict(g, ["T1", "T2"], model, {"T2"}, policy="split")
    t, new = step.true_state, step.state
    li, ci = t.indices(["T1", "S1"]), t.indices(["T2"])
    lam_t, lam_new, lam_s = t.information, new.information, step.approximation.information
    b = step.cf_scale
    assert step.lam_local is None and 0.0 < b <= 1.0
    scale = np.abs(lam_t).max()
    assert np.linalg.eigvalsh(lam_t - lam_new).min() >= -1e-9 * scale
    assert np.max(np.abs(lam_new[np.ix_(li, ci)])) == 0.0
    assert np.max(np.abs(lam_new[np.ix_(ci, ci)] - b * lam_s[np.ix_(ci, ci)])) <= 1e-12 * scale
    assert np.max(np.abs(new.mean() - t.mean())) <= 1e-9
    gap = lam_t - lam_new
    schur = gap[np.ix_(li, li)] - gap[np.ix_(li, ci)] @ np.linalg.solve(
        gap[np.ix_(ci, ci)], gap[np.ix_(ci, li)])
    assert np.max(np.abs(schur)) <= 1e-7 * scale
    marginal_l = lam_s[np.ix_(li, li)]
    loss = np.linalg.eigvalsh(marginal_l - lam_new[np.ix_(li, li)])
    assert loss.min() >= -1e-9 * scale and np.sum(loss > 1e-9 * scale) <= 4
    # the largest scalar local factor feasible at the same b, found independently by
    # bisection on Λ_t − blkdiag(aΛ̄_L, bΛ̃_C) ⪰ 0: the matrix block holds at least that
    def feasible(a: float) -> bool:
        trial = lam_new.copy()
        trial[np.ix_(li, li)] = a * marginal_l
        return np.linalg.eigvalsh(lam_t - trial).min() >= -1e-12 * scale

    lo, hi = 0.0, 1.0
    for _ in range(60):
        lo, hi = ((lo + hi) / 2, hi) if feasible((lo + hi) / 2) else (lo, (lo + hi) / 2)
    gain = np.linalg.eigvalsh(lam_new[np.ix_(li, li)] - lo * marginal_l)
    assert gain.min() >= -1e-9 * scale
    assert gain.max() > 1e-3 * scale


def test_check9_anchor_lambdas_and_every_cf_deflated() -> None:
    fleet, _, out = anchor_traces("hs_cf_conservative")
    lam = fleet.nodes["r0"].lambdas
    assert lam[0] == pytest.approx(0.584, abs=1e-3)  # k = 1
    assert lam[58] == pytest.approx(0.855, abs=1e-3)  # k = 59
    assert out["trace"] == pytest.approx(10.26, abs=0.01)  # ratio ≈ 3.0
    # CF bookkeeping with the same λ: the two CF copies stay equal (symmetric roles)
    cf0, cf1 = fleet.nodes["r0"].cfs["r1"].state, fleet.nodes["r1"].cfs["r0"].state
    assert cf0.max_abs_difference(cf1) <= 1e-9


@pytest.mark.parametrize(("mode", "runs"), [("hs_cf_conservative", 50), ("hs_cf_split", 50)])
def test_check9_conservative_monte_carlo_never_above_bound(mode, runs) -> None:
    res = run_monte_carlo(anchor(), mode, runs=runs, steps=100, seed=1)
    for r in ("r0", "r1"):
        mean, above, _below = res.nees_summary(r)
        assert above == 0.0
        assert mean < res.bounds(r)[0]  # conservative (3.90 in §12)


def test_check12_scalar_intermittent_exchange_hazard() -> None:
    def walk(g: InfoGaussian) -> InfoGaussian:  # x_{k+1} = x_k + w, q = 1
        f = InfoGaussian([("x", 1), ("x+", 1)], [[1.0, -1.0], [-1.0, 1.0]], [0.0, 0.0])
        return g.add(f).marginalize(["x"]).rename({"x+": "x"})

    meas = InfoGaussian([("x", 1)], [[1.0]], [0.0])  # r = 1
    prior = InfoGaussian([("x", 1)], [[1.0]], [0.0])
    robots = [prior, prior]
    central = prior
    cf = ChannelFilter(prior)
    for _ in range(2):
        robots = [walk(g).add(meas) for g in robots]
        central = walk(central).add(meas).add(meas)
        cf.replace(walk(cf.state))
    msg = prepare_cf_message(robots[1], cf, sender="r1", recipient="r0", seq=0)
    fused = fuse_cf_message(robots[0], msg, cf, receiver="r0")
    assert central.information[0, 0] == pytest.approx(2.7143, abs=1e-4)
    assert fused.information[0, 0] == pytest.approx(2.8667, abs=1e-4)  # overconfident


def test_augmented_with_diameter_rounds_is_exact_on_the_5t_3a_chain() -> None:
    """One round per step lags a step on the chain (diameter 2); ``diameter`` rounds do not."""
    sc = five_targets_chain()
    assert sc.diameter() == 2
    errors: dict[str, list[float]] = {"hs_cf_augmented": [], "hs_cf_augmented_diameter": []}
    for mode, out in errors.items():
        def check(fleet, out=out):
            for node in fleet.nodes.values():
                names = list(node.joint.names)
                out.append(node.joint.max_abs_difference(fleet.central.marginal(names)))

        fleet = run_fleet(sc, mode, 12, each=check)
        assert fleet.rounds == (2 if mode.endswith("diameter") else 1)
    assert max(errors["hs_cf_augmented_diameter"]) <= 1e-9
    assert max(errors["hs_cf_augmented"]) > 1e-2


def test_split_policy_search_emits_no_warning() -> None:
    """The split search stays where its cost is finite (it hit inf on 5T_3A at k = 1)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fleet = run_fleet(five_targets_chain(), "hs_cf_split", 10)
    for node in fleet.nodes.values():
        assert all(0.0 < v <= 1.0 for v in node.lambdas)


@pytest.mark.parametrize("mode", ["hs_cf_conservative", "hs_cf_split"])
def test_check9_every_cf_of_a_robot_deflated_by_its_common_factor(mode) -> None:
    """5T_3A r1 has two CFs (T2 to r0, T4 to r2): both get the robot's one common factor."""
    from estimation.fusion import predict_targets

    sc = five_targets_chain()
    rng = np.random.default_rng(3)
    truth = generate_truth(sc, 10, rng)
    fleet = Fleet(sc, mode)
    for _ in range(5):
        fleet.step(truth, rng)
        before = {r: {j: cf.state for j, cf in n.cfs.items()} for r, n in fleet.nodes.items()}
        fleet.predict()
        for r, node in fleet.nodes.items():
            lam = node.lambdas[-1]
            assert 0.0 < lam <= 1.0
            for j, cf in node.cfs.items():
                expect = predict_targets(before[r][j], list(cf.variables), sc.model).scaled(lam)
                assert cf.state.max_abs_difference(expect) <= 1e-9
        fleet.measure(truth, rng)
        fleet.exchange(rng)
        fleet.k += 1
    assert len(fleet.nodes["r1"].cfs) == 2
