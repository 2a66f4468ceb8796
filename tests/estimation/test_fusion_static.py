"""Static HS-CF against the centralized estimator (ddf-math §12 checks 3, 4, 5, 11, 15)."""

import numpy as np
import pytest

from estimation.channel import ChannelFilter
from estimation.fusion import (
    FusionMessage,
    fuse_cf_message,
    prepare_cf_message,
)
from estimation.gaussian import InfoGaussian
from estimation.scenarios.definitions import (
    RobotSpec,
    Scenario,
    cycle3,
    five_targets_chain,
    two_targets_two_robots,
)
from estimation.scenarios.fleet import Fleet
from estimation.scenarios.truth import generate_truth


def measured_fleet(scenario: Scenario, seed: int = 0, **kw) -> Fleet:
    rng = np.random.default_rng(seed)
    truth = generate_truth(scenario, 1, rng)
    fleet = Fleet(scenario, "hs_cf", **kw)
    fleet.measure(truth, rng)
    return fleet


def error_vs_central(fleet: Fleet, robot: str) -> float:
    names = list(fleet.scenario.robot(robot).variables)
    mine = fleet.nodes[robot].joint.marginal(names)
    return mine.max_abs_difference(fleet.central.marginal(names))


def test_check3_one_round_two_robots_is_centralized() -> None:
    fleet = measured_fleet(two_targets_two_robots().static())
    assert error_vs_central(fleet, "r0") > 1e-3  # before fusion: not yet
    fleet.exchange()
    for r in ("r0", "r1"):
        assert error_vs_central(fleet, r) <= 1e-12


def test_check4_chain_exact_after_diameter_rounds_and_stays_exact() -> None:
    fleet = measured_fleet(five_targets_chain().static())
    fleet.exchange()
    assert error_vs_central(fleet, "r1") <= 1e-12
    assert error_vs_central(fleet, "r0") > 1e-2
    assert error_vs_central(fleet, "r2") > 1e-2
    for _ in range(3):  # rounds 2, 3, 4
        fleet.exchange()
        for r in ("r0", "r1", "r2"):
            assert error_vs_central(fleet, r) <= 1e-12


def test_check5_zero_cf_double_counts_exactly_one_prior() -> None:
    fleet = measured_fleet(two_targets_two_robots().static(), zero_cf=True)
    fleet.exchange()
    names = list(fleet.scenario.robot("r1").variables)  # T2, S2
    mine = fleet.nodes["r1"].joint.marginal(names)
    central = fleet.central.marginal(names)
    delta = mine.information - central.information
    expected = np.zeros((6, 6))
    expected[:4, :4] = 0.01 * np.eye(4)
    assert np.max(np.abs(delta - expected)) <= 1e-12
    # with the CF set to the shared prior the error is zero (check 3)


def test_check11_cycle_hazard_reproduces_traces() -> None:
    fleet = measured_fleet(cycle3().static())
    central = np.trace(fleet.central.moments(["T1"])[1])
    traces = []
    for _ in range(4):
        fleet.exchange()
        traces.append(np.trace(fleet.nodes["r0"].joint.marginal(["T1"]).covariance()))
    assert central == pytest.approx(205.03, abs=5e-3)
    assert traces[0] == pytest.approx(central, abs=1e-9)
    assert traces[1:] == pytest.approx([203.06, 202.20, 201.72], abs=5e-3)


def test_check15_variable_order_does_not_matter() -> None:
    a = measured_fleet(two_targets_two_robots().static(), seed=3)
    rng = np.random.default_rng(3)
    b = measured_fleet(two_targets_two_robots().static(), seed=3)
    # b's robot 0 holds the same joint in a permuted order
    node = b.nodes["r0"]
    order = list(node.joint.names)
    rng.shuffle(order)
    node.joint = node.joint.reorder(order)
    a.exchange()
    b.exchange()
    for r in ("r0", "r1"):
        assert a.nodes[r].joint.max_abs_difference(b.nodes[r].joint) <= 1e-10


def test_check15_exact_names_t1_is_not_t10() -> None:
    robots = (RobotSpec("r0", ("T1", "T10"), ("S1",)), RobotSpec("r1", ("T10",), ("S2",)))
    sc = Scenario("names", robots, (("r0", "r1"),), dynamic=False)
    assert sc.common("r0", "r1") == ("T10",)
    fleet = measured_fleet(sc)
    fleet.exchange()
    assert [m.names for m in fleet.messages] == [("T10",), ("T10",)]
    for r in ("r0", "r1"):
        assert error_vs_central(fleet, r) <= 1e-12


def test_check15_message_content_independent_of_arrival_order() -> None:
    def run(reverse: bool) -> tuple[list[FusionMessage], Fleet]:
        fleet = measured_fleet(five_targets_chain().static(), seed=5)
        msgs = fleet.prepare()
        fleet.deliver(list(reversed(msgs)) if reverse else msgs)
        return msgs, fleet

    m1, f1 = run(False)
    m2, f2 = run(True)
    for a, b in zip(m1, m2, strict=True):
        assert np.array_equal(a.upper, b.upper) and np.array_equal(a.vector, b.vector)
    for r in f1.nodes:
        assert f1.nodes[r].joint.max_abs_difference(f2.nodes[r].joint) <= 1e-10


def test_cf_message_is_marginal_minus_cf_and_fusion_only_changes_common_block() -> None:
    rng = np.random.default_rng(9)
    a = rng.normal(size=(10, 10))
    joint = InfoGaussian([("T1", 4), ("S1", 2), ("T2", 4)], a @ a.T + 10 * np.eye(10),
                         rng.normal(size=10))
    cf = ChannelFilter(InfoGaussian([("T2", 4)], 0.01 * np.eye(4), np.zeros(4)))
    msg = prepare_cf_message(joint, cf, sender="r0", recipient="r1", seq=0)
    expected = np.linalg.inv(np.linalg.inv(joint.information)[6:, 6:]) - 0.01 * np.eye(4)
    assert np.max(np.abs(msg.information() - expected)) <= 1e-10
    fused = fuse_cf_message(joint, msg.__class__(**{**msg.__dict__, "sender": "r1",
                                                      "recipient": "r0"}), cf, receiver="r0")
    diff = fused.information - joint.information
    assert np.max(np.abs(diff[:6, :])) == 0.0 and np.max(np.abs(diff[:, :6])) == 0.0
