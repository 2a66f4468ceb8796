"""A prediction step computed ahead (``FusionAgent.prepare_prediction``) is the same
step: committed when its inputs are unchanged, recomputed when they changed."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from estimation.fusion.agent import FusionAgent
from estimation.fusion.messages import MessageKind
from estimation.models import TARGET_DIM
from estimation.scenarios.definitions import anchor
from estimation.scenarios.fleet import prior


def _target_prior(names):
    return prior([(n, TARGET_DIM) for n in names])


def _agent(prediction: str):
    sc = anchor()
    spec = sc.robots[0]
    agent = FusionAgent(spec.name, sc.model, _target_prior, prediction=prediction)
    for peer in sc.neighbours(spec.name):
        agent.add_link(peer, MessageKind.HS_CF, sc.common(spec.name, peer))
    belief = prior(spec.blocks)
    rng = np.random.default_rng(0)
    n = belief.dim
    a = rng.normal(size=(n, n))
    belief = belief.add(type(belief)(belief.blocks, a @ a.T, rng.normal(size=n)))
    return agent, belief, list(spec.targets)


def _same(a, b) -> bool:
    return (
        a.blocks == b.blocks
        and np.array_equal(a.information, b.information)
        and np.array_equal(a.information_vector, b.information_vector)
    )


@pytest.mark.parametrize("prediction", ["conservative", "filter"])
def test_prepared_step_is_bit_identical_to_the_plain_step(prediction: str) -> None:
    plain, belief, targets = _agent(prediction)
    ahead = copy.deepcopy(plain)
    expected, local = plain.predict(belief, targets)
    ahead.prepare_prediction(belief, targets)
    assert list(ahead.lambdas) == []  # preparing commits nothing
    cf_states = {p: link.cf.state for p, link in ahead.links.items()}
    assert all(_same(cf_states[p], link.cf.state) for p, link in ahead.links.items())
    got, local_ahead = ahead.predict(belief, targets)
    assert _same(got, expected) and local_ahead == local
    assert list(ahead.lambdas) == list(plain.lambdas)
    for peer, link in plain.links.items():
        assert _same(ahead.links[peer].cf.state, link.cf.state)


def test_a_changed_belief_is_predicted_afresh() -> None:
    plain, belief, targets = _agent("conservative")
    ahead = copy.deepcopy(plain)
    ahead.prepare_prediction(belief, targets)
    changed = belief.scaled(0.5)  # e.g. a detection came in after preparing
    peer = next(iter(ahead.links))
    for agent in (plain, ahead):  # e.g. an acknowledgement updated the CF
        agent.links[peer].cf.deflate(0.9)
    expected, _ = plain.predict(changed, targets)
    got, _ = ahead.predict(changed, targets)
    assert _same(got, expected)
    assert _same(ahead.links[peer].cf.state, plain.links[peer].cf.state)
    assert list(ahead.lambdas) == list(plain.lambdas)


def test_a_cf_changed_after_preparing_is_predicted_afresh() -> None:
    plain, belief, targets = _agent("conservative")
    ahead = copy.deepcopy(plain)
    ahead.prepare_prediction(belief, targets)
    peer = next(iter(ahead.links))
    stale = ahead._prepared.cfs[peer][1]  # what was prepared for the old CF
    for agent in (plain, ahead):  # an acknowledgement updated the CF after preparing
        agent.links[peer].cf.deflate(0.9)
    expected, _ = plain.predict(belief, targets)
    got, _ = ahead.predict(belief, targets)
    assert _same(got, expected)
    assert _same(ahead.links[peer].cf.state, plain.links[peer].cf.state)
    assert not _same(ahead.links[peer].cf.state, stale)


def test_an_agent_keeps_only_its_newest_deflation_factors(monkeypatch) -> None:
    """A robot node predicts for hours: the λ history is bounded (``LAMBDA_HISTORY``)."""
    import estimation.fusion.agent as agent_module

    monkeypatch.setattr(agent_module, "LAMBDA_HISTORY", 3)
    agent, belief, targets = _agent("conservative")
    for _ in range(5):
        belief, _ = agent.predict(belief, targets)
    assert len(agent.lambdas) == 3 and all(0.0 < lam <= 1.0 for lam in agent.lambdas)
