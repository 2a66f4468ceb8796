"""The per-robot fusion agent: it reproduces the synchronous harness, and its link
state machine degrades HS-CF to HS-CI whenever the channel-filter copies may differ."""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pytest

from estimation.fusion.agent import FusionAgent
from estimation.fusion.messages import MessageKind, MessageRoutingError, MessageVariableError
from estimation.fusion.wire import Ack
from estimation.models import TARGET_DIM
from estimation.scenarios.definitions import anchor, cycle3
from estimation.scenarios.fleet import Fleet, measurement_factors, prior, sum_factors
from estimation.scenarios.truth import generate_truth


def _target_prior(names):
    return prior([(n, TARGET_DIM) for n in names])


def _agents(sc, prediction, rule):
    agents, beliefs = {}, {}
    for spec in sc.robots:
        agent = FusionAgent(spec.name, sc.model, _target_prior, prediction=prediction)
        for peer in sc.neighbours(spec.name):
            agent.add_link(peer, rule, sc.common(spec.name, peer))
        agents[spec.name], beliefs[spec.name] = agent, prior(spec.blocks)
    return agents, beliefs


@pytest.mark.parametrize(
    ("scenario", "mode", "prediction", "rule"),
    [
        (anchor, "hs_cf_conservative", "conservative", MessageKind.HS_CF),
        (anchor, "hs_cf", "filter", MessageKind.HS_CF),
        (cycle3, "hs_ci", "filter", MessageKind.HS_CI),
    ],
)
def test_agents_reproduce_the_synchronous_harness(scenario, mode, prediction, rule) -> None:
    sc = scenario()
    rng = np.random.default_rng(3)
    truth = generate_truth(sc, 25, rng)
    fleet = Fleet(sc, mode)
    agents, beliefs = _agents(sc, prediction, rule)
    for k in range(25):
        mine = copy.deepcopy(rng)
        fleet.step(truth, rng)
        for spec in sc.robots:
            if k > 0:
                beliefs[spec.name], _ = agents[spec.name].predict(beliefs[spec.name], spec.targets)
        for spec in sc.robots:
            factors = measurement_factors(sc, spec, truth, k, mine)
            beliefs[spec.name] = beliefs[spec.name].add(sum_factors(spec.blocks, factors))
        messages = [
            agents[name].prepare(beliefs[name], peer)
            for name in sorted(agents)
            for peer in sc.neighbours(name)
        ]
        for msg in messages:
            beliefs[msg.recipient], ack = agents[msg.recipient].receive(beliefs[msg.recipient], msg)
            if ack is not None:
                assert agents[msg.sender].acknowledged(ack)
        for name, node in fleet.nodes.items():
            assert beliefs[name].max_abs_difference(node.joint) <= 1e-9, (k, name)
    for agent in agents.values():
        assert all(link.degraded is None for link in agent.links.values())


def _pair():
    sc = anchor()
    agents, beliefs = _agents(sc, "filter", MessageKind.HS_CF)
    return agents["r0"], agents["r1"], beliefs["r0"], beliefs["r1"]


def test_a_lost_ack_degrades_the_link_at_the_next_round() -> None:
    a, b, ba, bb = _pair()
    msg = a.prepare(ba, "r1")
    bb, ack = b.receive(bb, msg)
    assert ack is not None  # ... and it is lost on the way back
    assert a.links["r1"].rule is MessageKind.HS_CF
    nxt = a.prepare(ba, "r1")
    assert (
        a.links["r1"].rule is MessageKind.HS_CI and "no acknowledgement" in a.links["r1"].degraded
    )
    assert nxt.kind is MessageKind.HS_CI
    # the other end degrades when it sees the HS-CI message, and fuses it by CI
    _, ack2 = b.receive(bb, nxt)
    assert ack2 is None and b.links["r0"].rule is MessageKind.HS_CI
    assert "switched" in b.links["r0"].degraded


def test_acks_update_the_sender_cf_only_once_and_only_for_our_epoch() -> None:
    a, b, ba, bb = _pair()
    msg = a.prepare(ba, "r1")
    _, ack = b.receive(bb, msg)
    assert not a.acknowledged(Ack("r1", "r0", ack.seq, ack.epoch + 1))  # another epoch
    assert a.acknowledged(ack)
    assert not a.acknowledged(ack)  # duplicate
    assert a.links["r1"].cf.state.max_abs_difference(b.links["r0"].cf.state) <= 1e-12


def test_rejected_messages_leave_belief_and_cf_unchanged() -> None:
    a, b, ba, bb = _pair()
    msg = a.prepare(ba, "r1")
    cf_before = b.links["r0"].cf.state
    bad = replace(msg, blocks=(("T10", 4),))
    with pytest.raises(MessageVariableError):
        b.receive(bb, bad)
    assert b.links["r0"].cf.state is cf_before and b.links["r0"].rejected == 1
    with pytest.raises(MessageRoutingError):
        a.receive(ba, msg)  # our own message is not from our neighbour


def test_peer_restart_degrades_and_an_hs_cf_message_is_then_refused() -> None:
    a, b, ba, bb = _pair()
    a.peer_restarted("r1", epoch=7)
    assert a.links["r1"].rule is MessageKind.HS_CI and "restarted" in a.links["r1"].degraded
    fresh = b.prepare(bb, "r0")  # the restarted robot still speaks HS-CF
    with pytest.raises(MessageRoutingError):
        a.receive(ba, fresh)
    ci = a.prepare(ba, "r1")
    b.receive(bb, ci)
    assert b.links["r0"].rule is MessageKind.HS_CI


def test_a_missed_round_degrades_hs_cf() -> None:
    a, _, _, _ = _pair()
    a.missed("r1", 1.5)
    assert a.links["r1"].rule is MessageKind.HS_CI and "1.500" in a.links["r1"].degraded
