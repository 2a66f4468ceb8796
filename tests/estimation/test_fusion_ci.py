"""HS-CI and dropouts (ddf-math §12 checks 10 and 13)."""

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from estimation.fusion import ci_weight, fuse_ci_message, prepare_ci_message
from estimation.gaussian import InfoGaussian
from estimation.scenarios.definitions import anchor, cycle3
from estimation.scenarios.fleet import Fleet
from estimation.scenarios.montecarlo import run_monte_carlo
from estimation.scenarios.truth import generate_truth


@pytest.fixture(autouse=True)
def _one_blas_thread():
    with threadpool_limits(1):
        yield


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
    # ω is the determinant minimiser to the search tolerance
    grid = np.linspace(0, 1, 2001)
    best = grid[np.argmax([np.linalg.slogdet(w * a + (1 - w) * b)[1] for w in grid])]
    assert abs(omega - best) <= 1e-3
    assert abs(ci_weight(a, b) - omega) == 0.0


@pytest.mark.parametrize(("scenario", "robots"), [(anchor, 2), (cycle3, 3)])
def test_check10_monte_carlo_tree_and_cycle_never_above_bound(scenario, robots) -> None:
    res = run_monte_carlo(scenario(), "hs_ci", runs=50, steps=100, seed=2)
    assert len(res.nees_robot) == robots
    for r in res.nees_robot:
        mean, above, _ = res.nees_summary(r, confidence=0.95)
        _, hi = res.bounds(r)
        central_above = float(np.mean(res.nees_central[r].mean(axis=0) > hi))
        # at most as often above the bound as the (consistent) centralized estimator on the
        # same runs; seed 2 has a stretch (k = 65-71) where even the centralized one is above
        assert above <= min(central_above, 0.05)
        assert 4.0 < mean < 6.0  # §12: tree 5.1-5.2, cycle 4.7-4.8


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
    res = run_monte_carlo(anchor(), "hs_ci", runs=30, steps=60, seed=5, delivery=delivery,
                          replicas=1)
    for r in res.nees_robot:
        assert res.nees_summary(r)[1] == 0.0
