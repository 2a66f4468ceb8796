"""HS-CI and dropouts (ddf-math §12 checks 10 and 13)."""

import numpy as np
import pytest

from estimation.fusion import ci_weight, fuse_ci_message, prepare_ci_message
from estimation.fusion.hs_ci import OMEGA_LOGDET_TOL
from estimation.gaussian import InfoGaussian
from estimation.scenarios.definitions import (
    anchor,
    cycle3,
    five_targets_chain,
    team,
    two_targets_two_robots,
)
from estimation.scenarios.fleet import Fleet
from estimation.scenarios.montecarlo import run_monte_carlo
from estimation.scenarios.truth import generate_truth


def random_joint(seed: int) -> InfoGaussian:
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(8, 8))
    return InfoGaussian([("S1", 2), ("T1", 4), ("X", 2)], a @ a.T + 2 * np.eye(8),
                        rng.normal(size=8))


def test_check10_identical_inputs_unchanged() -> None:
    joint = random_joint(1)
    msg = prepare_ci_message(joint, ["T1"], sender="r1", recipient="r0", seq=0)
    fused, omega = fuse_ci_message(joint, msg, ["T1"], receiver="r0")
    assert 0.0 <= omega <= 1.0
    assert fused.max_abs_difference(joint) <= 1e-12


def test_check10_local_blocks_kept_and_common_marginal_is_ci_combination() -> None:
    mine, theirs = random_joint(2), random_joint(3)
    msg = prepare_ci_message(theirs, ["T1"], sender="r1", recipient="r0", seq=0)
    fused, omega = fuse_ci_message(mine, msg, ["T1"], receiver="r0")
    local = ["S1", "X"]
    assert np.array_equal(fused.information_block(local), mine.information_block(local))
    assert np.array_equal(fused.information_block(local, ["T1"]),
                          mine.information_block(local, ["T1"]))
    a, b = mine.marginal(["T1"]).information, theirs.marginal(["T1"]).information
    assert np.max(np.abs(fused.marginal(["T1"]).information
                         - (omega * a + (1 - omega) * b))) <= 1e-9
    # ω is the determinant minimiser to the search tolerance (an interior optimum)
    grid = np.linspace(0, 1, 2001)
    best = grid[np.argmax([np.linalg.slogdet(w * a + (1 - w) * b)[1] for w in grid])]
    assert 0.0 < best < 1.0
    assert abs(omega - best) <= 1e-3
    assert abs(ci_weight(a, b) - omega) == 0.0


def test_ci_weight_keeps_a_clear_end_point() -> None:
    """The receiver knows much more (or much less): ω* = 1 (or 0), as in §7."""
    rng = np.random.default_rng(7)
    m = rng.normal(size=(4, 4))
    a = m @ m.T + np.eye(4)
    assert ci_weight(10.0 * a, a) == 1.0
    assert ci_weight(a, 10.0 * a) == 0.0


def test_ci_weight_keeps_the_optimum_when_half_is_measurably_worse() -> None:
    """log det at ½ more than δ below the optimum: the §7 weight stands."""
    a = np.eye(4)
    b = np.eye(4) * 1.01
    assert 4 * np.log(1.01) - 4 * np.log(1.005) > 4 * OMEGA_LOGDET_TOL  # f(0) − f(½) > δ
    assert ci_weight(a, b) == 0.0
    assert ci_weight(b, a) == 1.0


def test_ci_weight_breaks_a_flat_determinant_toward_one_half() -> None:
    """Equal or nearly equal information (f varies by less than δ): ω = ½, the blend
    that is never worse than either input whatever their correlation."""
    rng = np.random.default_rng(8)
    m = rng.normal(size=(4, 4))
    a = m @ m.T + np.eye(4)
    assert ci_weight(a, a) == 0.5
    assert ci_weight(a, a * (1 + 1e-4)) == 0.5
    assert ci_weight(a * (1 + 1e-4), a) == 0.5
    # the ½-blend's error covariance (2P + X + Xᵀ)/4 ⪯ P for any admissible X
    p = np.linalg.inv(a)
    for _ in range(20):
        g = rng.normal(size=(8, 8))
        joint = g @ g.T  # any joint covariance of two errors: whiten its diagonal blocks
        l1, l2 = np.linalg.cholesky(joint[:4, :4]), np.linalg.cholesky(joint[4:, 4:])
        cross = np.linalg.solve(l1, np.linalg.solve(l2, joint[4:, :4]).T)
        root = np.linalg.cholesky(p)
        x = root @ cross @ root.T  # cross-covariance of two errors, each of cov P
        blend = (2 * p + x + x.T) / 4
        assert np.linalg.eigvalsh(p - blend).min() >= -1e-12


def nees_stats(res, robot):
    """(mean NEES, its standard error over runs, fraction of steps above the upper bound)."""
    per_run = res.nees_robot[robot].mean(axis=1)
    _, above, _ = res.nees_summary(robot)
    return float(per_run.mean()), float(per_run.std(ddof=1) / np.sqrt(res.runs)), above


@pytest.mark.parametrize(("scenario", "robots"),
                         [(anchor, 2), (cycle3, 3), (five_targets_chain, 3)])
def test_check10_hs_ci_monte_carlo_no_step_above_the_bound(scenario, robots) -> None:
    """HS-CI, M = 50, N = 100, seed 1, on a tree, a cycle and the 5T_3A chain: 0 % of
    steps above the 95 % upper bound for every robot (check 10), conservative on average
    (mean NEES below n) but not by inflation (above 0.6 n).

    Seed 1: anchor 4.60-4.65 (n = 6), cycle 4.13-4.35 (n = 6), chain 8.86-8.93 (n = 10)
    and 12.14 (n = 14). Before ω = ½ in the determinant's flat zone
    (:func:`~estimation.fusion.hs_ci.ci_weight`) the cycle's r1 was above at k = 1-3
    (its estimate was its own Kalman filter's) and the chain's end robots at 2-22 % of
    the steps (benchmarks/results/ci_consistency.md then and now). HS-CI is still not
    provably consistent: test_fusion_ci_full.py proves the hidden dependency on 2T_2A.
    """
    res = run_monte_carlo(scenario(), "hs_ci", runs=50, steps=100, seed=1)
    assert len(res.nees_robot) == robots
    for r in res.nees_robot:
        mean, _se, above = nees_stats(res, r)
        assert above == 0.0, r
        assert 0.6 * res.dims[r] < mean < res.dims[r], r


@pytest.mark.parametrize("scenario", [anchor, cycle3])
def test_ci_full_monte_carlo_not_overconfident(scenario) -> None:
    """Full-joint CI, M = 50, N = 100, seed 0, tree and cycle, every robot: mean NEES ≤
    n + 2 SE over the independent runs (it is provably consistent, E[NEES] ≤ n) and at
    most 5 % of steps above the bound.

    0 % is reached on the anchor only here: ω* = 1 at every exchange on these scenarios
    (test_ci_full_weight_is_one_at_every_exchange_on_the_five_scenarios), so the robots
    run their own exact filters and show the chance excursions of an exact filter (cycle
    r1: k = 7, 52, 53). The share of steps above is a noisy statistic: the static bias
    errors tie a run's steps together, and an exact filter reaches 11 % (2T_2A r1, seed
    1). 2T_2A and 5T_3A at M = 50, N = 100 on four seeds are in
    benchmarks/results/ci_consistency.md (not run here, to keep the suite's runtime).
    """
    sc = scenario()
    res = run_monte_carlo(sc, "ci_full", runs=50, steps=100, seed=0)
    for r in res.nees_robot:
        mean, se, above = nees_stats(res, r)
        assert mean <= res.dims[r] + 2 * se
        assert above <= 0.05


@pytest.mark.parametrize("delivery", [0.5, 0.9])
def test_check13_dropouts_cf_copies_identical_when_updated_on_ack(delivery) -> None:
    rng = np.random.default_rng(4)
    sc = anchor()
    truth = generate_truth(sc, 40, rng)
    fleet = Fleet(sc, "hs_cf", delivery=delivery)
    dropped = 0
    for _ in range(40):
        fleet.step(truth, rng)
        dropped += 2 - len(fleet.messages)
        a, b = fleet.nodes["r0"].cfs["r1"].state, fleet.nodes["r1"].cfs["r0"].state
        assert a.max_abs_difference(b) <= 1e-9
    assert dropped > 0


@pytest.mark.parametrize("delivery", [0.5, 0.9])
def test_check13_dropouts_hs_ci_nees_under_upper_bound(delivery) -> None:
    res = run_monte_carlo(anchor(), "hs_ci", runs=20, steps=50, seed=5, delivery=delivery,
                          replicas=1)
    for r in res.nees_robot:
        assert res.nees_summary(r)[1] == 0.0


@pytest.mark.parametrize(("scenario", "steps"), [
    (anchor, 100), (cycle3, 100), (two_targets_two_robots, 100), (five_targets_chain, 100),
    (team, 50),  # the 100-target team, over the benchmark's N
])
def test_ci_full_weight_is_one_at_every_exchange_on_the_five_scenarios(scenario, steps) -> None:
    """ω* = 1 at every exchange (robots with comparable sensors never pass the trace test
    of estimation/fusion/ci_full.py), so ci_full is each robot's own filter here: exactly
    consistent, with no fusion gain. Information matrices do not depend on the data, so
    one run decides it for every Monte Carlo run."""
    sc = scenario()
    rng = np.random.default_rng(0)
    truth = generate_truth(sc, steps, rng)
    fleet = Fleet(sc, "ci_full")
    for _ in range(steps):
        fleet.step(truth, rng)
    for node in fleet.nodes.values():
        assert len(node.omegas) == steps * len(sc.neighbours(node.spec.name))
        assert set(node.omegas) == {1.0}
