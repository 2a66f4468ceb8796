"""Windowed conservative filtering (``hs_cf_window``, estimation/fusion/conservative.py)."""

import numpy as np
import pytest
from fusion_helpers import biased_joint, run_fleet

from estimation.fusion import (
    conservative_marginalize,
    conservative_predict,
    message_bytes,
    predict_targets,
)
from estimation.gaussian import InfoGaussian
from estimation.models import ConstantVelocityModel, target_position_factor
from estimation.scenarios.definitions import anchor, five_targets_chain
from estimation.scenarios.fleet import Fleet
from estimation.scenarios.montecarlo import run_monte_carlo


def test_marginalizing_the_newest_past_is_the_conservative_prediction() -> None:
    model = ConstantVelocityModel()
    g = biased_joint(5)
    for policy in ("uniform", "split"):
        direct = conservative_predict(g, ["T1", "T2"], model, {"T2"}, policy=policy)
        kept = predict_targets(g, ["T1", "T2"], model, keep_past_as={"T1": "T1@0", "T2": "T2@0"})
        window = conservative_marginalize(kept, {"T1@0": "T1", "T2@0": "T2"}, {"T2"},
                                          policy=policy)
        assert window.cf_scale == pytest.approx(direct.cf_scale, abs=1e-9)
        names = list(direct.state.names)
        assert window.state.reorder(names).max_abs_difference(direct.state) <= 1e-9


def test_marginalizing_several_past_states_of_several_commons() -> None:
    """Three steps kept of T1 (local), T2 and T3 (common, never coupled to each other):
    Λ_new ⪯ Λ_t, the mean kept, local and common decoupled, T2-T3 stays zero although
    the bias S1, coupled to both, makes their marginal dense, and every kept past state
    is gone."""
    model = ConstantVelocityModel()
    rng = np.random.default_rng(11)
    names = [("T1", 4), ("S1", 2), ("T2", 4), ("T3", 4)]
    g = InfoGaussian.from_moments(names, rng.normal(size=14), np.diag([50.0] * 14))
    history: dict[str, str] = {}
    for k in range(3):
        for target in ("T1", "T2", "T3"):
            g = g.add(target_position_factor(target, "S1", rng.normal(size=2),
                                             np.diag([1.0, 5.0])))
        g = predict_targets(g, ["T2", "T3"], model,
                            keep_past_as={"T2": f"T2@{k}", "T3": f"T3@{k}"})
        g = predict_targets(g, ["T1"], model)
        history.update({f"T2@{k}": "T2", f"T3@{k}": "T3"})
    for policy in ("uniform", "split"):
        step = conservative_marginalize(g, history, {"T2", "T3"}, policy=policy)
        t, new = step.true_state, step.state
        assert set(new.names) == {"T1", "S1", "T2", "T3"}
        scale = np.abs(t.information).max()
        assert np.linalg.eigvalsh(t.information - new.reorder(list(t.names)).information
                                  ).min() >= -1e-9 * scale
        assert np.max(np.abs(new.reorder(list(t.names)).mean() - t.mean())) <= 1e-9
        assert np.max(np.abs(new.information_block(["T1", "S1"], ["T2", "T3"]))) == 0.0
        assert np.max(np.abs(new.information_block(["T2"], ["T3"]))) == 0.0
        assert np.max(np.abs(t.marginal(["T2", "T3"]).information_block(["T2"], ["T3"]))) > 0
        assert 0.0 < step.cf_scale < 1.0


def test_an_indefinite_sparsified_common_block_keeps_its_component() -> None:
    """Commons A-B and B-C adjacent, A-C not, and a local variable that makes the A-C
    marginal 0.75: deleting it would leave [[1, .75, 0], [.75, 1, .75], [0, .75, 1]],
    indefinite; the connected component A-B-C keeps its cross blocks instead."""
    marginal = np.full((3, 3), 0.75) + 0.25 * np.eye(3)
    v = np.array([1.0, 0.0, -0.75])  # Λ_LC with Λ_LL = 1: the joint's A-C entry is 0
    lam = np.block([[np.ones((1, 1)), v[None, :]], [v[:, None], marginal + np.outer(v, v)]])
    joint = InfoGaussian([("L", 1), ("A", 1), ("B", 1), ("C", 1)], lam, np.zeros(4))
    assert joint.information_block(["A"], ["C"])[0, 0] == 0.0
    step = conservative_marginalize(joint, {}, {"A", "B", "C"})
    block = step.approximation.information_block(["A", "B", "C"])
    assert np.allclose(block, marginal)
    assert np.linalg.eigvalsh(lam - step.state.information).min() >= -1e-12


def test_a_one_step_window_is_per_step_split_filtering() -> None:
    """window = 1 marginalizes the past every step: the same joints and CFs as
    ``hs_cf_split`` on the 5T_3A chain (the middle robot has two CFs)."""
    split = run_fleet(five_targets_chain(), "hs_cf_split", 12)
    window = run_fleet(five_targets_chain(), "hs_cf_window", 12, window=1)
    for name, node in split.nodes.items():
        other = window.nodes[name]
        assert other.joint.reorder(list(node.joint.names)).max_abs_difference(node.joint) <= 1e-9
        for j, cf in node.cfs.items():
            assert other.cfs[j].state.max_abs_difference(cf.state) <= 1e-9
        assert np.allclose(other.lambdas, node.lambdas, atol=1e-9)


def target_trace_ratios(scenario, mode, steps):
    """Per step: the worst tr P_ddf / tr P_cent over every robot's targets. Information
    matrices do not depend on the data, so one run decides it."""
    worst: list[float] = []

    def record(fleet):
        ratios = []
        for node in fleet.nodes.values():
            for t in node.spec.targets:
                mine = np.trace(node.joint.marginal([t]).covariance())
                central = np.trace(fleet.central.marginal([t]).covariance())
                ratios.append(mine / central)
        worst.append(max(ratios))

    run_fleet(scenario, mode, steps, each=record)
    return np.asarray(worst)


@pytest.mark.parametrize(("scenario", "steady"), [(anchor, 1.29), (five_targets_chain, 1.48)])
def test_the_window_keeps_every_target_within_1_5_of_centralized(scenario, steady) -> None:
    """The issue's aim, tr ratio <= 1.5 on targets, for every robot and target at every
    step k = 50-99, the window's worst step (right after its marginalization) included;
    per-step split filtering is above 2 on the same runs. (5T_3A reaches it at k = 41:
    1.87 at k = 10.)"""
    window = target_trace_ratios(scenario(), "hs_cf_window", 100)[50:]
    split = target_trace_ratios(scenario(), "hs_cf_split", 100)[50:]
    assert window.max() <= 1.5
    assert window.max() == pytest.approx(steady, abs=0.01)
    assert split.min() > 2.0


def test_the_window_monte_carlo_never_above_the_bound() -> None:
    """Anchor, M = 50, N = 100, seed 1: 0 % of steps above the 95 % NEES upper bound."""
    res = run_monte_carlo(anchor(), "hs_cf_window", runs=50, steps=100, seed=1)
    for r in ("r0", "r1"):
        mean, above, _below = res.nees_summary(r)
        assert above == 0.0
        assert mean < res.dims[r]


def test_messages_hold_at_most_a_window_of_past_states() -> None:
    sizes: list[int] = []
    run_fleet(anchor(), "hs_cf_window", 12, window=3,
              each=lambda f: sizes.extend(m.dim for m in f.messages))
    assert max(sizes) == 4 * (1 + 2)  # T1 now and its two newest past states
    assert min(sizes) == 4


def test_bytes_per_message_are_one_runs_whatever_the_replicas() -> None:
    """A replicated message is over every replica's commons (its upper triangle grows with
    their square): the reported bytes are one run's, the wire size of the messages an
    unreplicated fleet sends, with 1 or 10 replicas."""
    sent: list[int] = []
    run_fleet(anchor(), "hs_cf_window", 8,
              each=lambda f: sent.extend(message_bytes(m) for m in f.messages))
    one = run_monte_carlo(anchor(), "hs_cf_window", runs=2, steps=8, replicas=1)
    ten = run_monte_carlo(anchor(), "hs_cf_window", runs=10, steps=8, replicas=10)
    assert one.bytes_per_message == pytest.approx(np.mean(sent))
    assert ten.bytes_per_message == pytest.approx(np.mean(sent))


def test_a_window_shorter_than_one_step_is_refused() -> None:
    with pytest.raises(ValueError, match="window"):
        Fleet(anchor(), "hs_cf_window", window=0)
