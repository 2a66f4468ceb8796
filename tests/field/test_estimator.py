"""The robot estimator composes SLAM, tracking and fusion without changing the math:
alone it equals the single graph; in a pair it fuses consistently and gains accuracy."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pytest

from estimation.fusion.messages import FusionMessage, MessageKind
from estimation.metrics import chi2_bounds
from estimation.slam.linear import GpsLagFilter, LandmarkSmoother
from estimation.testbed.single_graph import single_graph
from estimation.testbed.world import LinearWorld, RobotSpec, TargetSpec, WorldConfig
from estimation.types import TargetDetection
from field.estimator import EstimatorSpec, LinkSpec, RobotEstimator

TARGETS = [
    TargetSpec("T1", (2.0, 0.3, 1.0, 0.1), (0.2, 0.1), 0.5),
    TargetSpec("T2", (-3.0, -0.2, 2.0, 0.3), (0.0, 0.3), 0.2),
]


def _pump(ests: Mapping[str, RobotEstimator], final: bool = False) -> None:
    """Synchronous transport: open due rounds, deliver every frame, close complete rounds."""
    progress = True
    while progress:
        progress = False
        outbox = []
        for e in ests.values():
            if e.round_due():
                outbox += e.open_round()
                progress = True
        while outbox:
            frame = outbox.pop(0)
            reply = ests[frame.recipient].receive(frame)
            if reply is not None:
                outbox.append(reply)
        for e in ests.values():
            if e.round_open and (e.round_complete() or final):
                e.close_round()
                progress = True


def _run(world: LinearWorld, ests: Mapping[str, RobotEstimator]) -> None:
    events = sorted(
        ((m.stamp, i, name, m) for name in ests for i, m in enumerate(world.stream(name))),
        key=lambda e: (e[0], e[2], e[1]),
    )
    for _, _, name, m in events:
        ests[name].ingest(m)
        _pump(ests)
    _pump(ests, final=True)


def test_alone_the_estimator_equals_the_single_graph() -> None:
    world = LinearWorld(WorldConfig(seed=4, duration=10.0), [RobotSpec("r1", radius=6.0)], TARGETS)
    slam = LandmarkSmoother(world.prior("r1"))
    spec = EstimatorSpec(
        "r1",
        ("T1", "T2"),
        dt=0.1,
        process_noise=world.model.q,
        prior_variance=25.0,
        prediction="filter",
        fusion_period=1.0,
        max_poses=None,
    )
    est = RobotEstimator(spec, slam)
    _run(world, {"r1": est})
    assert est.counts["detections_used"] >= 10 and est.counts["rounds_missed"] == 0
    est.tracking.exchange()
    priors = {t: (np.zeros(4), 25.0 * np.eye(4)) for t in ("T1", "T2")}
    ref = single_graph(
        "r1",
        world.prior("r1"),
        world.stream("r1"),
        priors,
        end_stamp=est.tracking.time,
        model=world.model,
    )
    mean, cov = est.tracking.target_marginal(["T1", "T2"]).to_moments()
    ref_mean, ref_cov = ref.moments(["T1", "T2"])
    assert np.abs(mean - ref_mean).max() < 1e-9 and np.abs(cov - ref_cov).max() < 1e-9


def _pair(seed: int, rule: MessageKind | None, prediction: str) -> dict[str, RobotEstimator]:
    world = LinearWorld(
        WorldConfig(seed=seed, duration=8.0, detection_period=0.5),
        [RobotSpec("r1", radius=6.0), RobotSpec("r2", radius=5.0, phase=2.0)],
        TARGETS,
    )
    links = {"r1": ("r2",), "r2": ("r1",)} if rule else {"r1": (), "r2": ()}
    engines = {
        "r1": LandmarkSmoother(world.prior("r1")),
        "r2": GpsLagFilter(world.prior("r2"), lag=4.0),
    }
    ests = {}
    for name, peers in links.items():
        spec = EstimatorSpec(
            name,
            ("T1", "T2"),
            tuple(LinkSpec(p, rule, ("T1",)) for p in peers if rule),
            dt=0.1,
            process_noise=world.model.q,
            prior_variance=25.0,
            prediction=prediction,
            fusion_period=0.5,
            max_poses=4,
        )
        ests[name] = RobotEstimator(spec, engines[name])
    _run(world, ests)
    for e in ests.values():
        e.world = world  # type: ignore[attr-defined]
    return ests


def _errors(ests: Mapping[str, RobotEstimator]) -> tuple[list[float], list[float]]:
    nees, sq = [], []
    for e in ests.values():
        world = e.world  # type: ignore[attr-defined]
        for est in e.target_estimates():
            if est.target_id != "T1":
                continue
            err = est.mean - world.target_state("T1", est.stamp)
            nees.append(float(err @ np.linalg.solve(est.covariance, err)))
            sq.append(float(err[0] ** 2 + err[2] ** 2))
    return nees, sq


@pytest.mark.parametrize(
    ("rule", "prediction"),
    [(MessageKind.HS_CF, "conservative"), (MessageKind.HS_CI, "filter")],
)
def test_pair_fuses_consistently_and_gains_accuracy(rule: MessageKind, prediction: str) -> None:
    runs = 12
    nees, sq_fused, sq_alone = [], [], []
    for seed in range(runs):
        fused = _pair(seed, rule, prediction)
        for e in fused.values():
            assert e.counts["messages_fused"] >= 10
            assert all(link.degraded is None for link in e.agent.links.values())
        n, s = _errors(fused)
        nees += n
        sq_fused += s
        sq_alone += _errors(_pair(seed, None, "filter"))[1]
    _, upper = chi2_bounds(len(nees), 4)
    assert np.mean(nees) < upper
    assert np.mean(sq_fused) < np.mean(sq_alone)


def test_frames_for_other_rounds_wait_or_are_late() -> None:
    ests = _pair(0, MessageKind.HS_CI, "filter")
    e = ests["r1"]
    msg = FusionMessage.from_gaussian(
        e.tracking.target_marginal(["T1"]),
        sender="r2",
        recipient="r1",
        seq=999,
        epoch=0,
        kind=MessageKind.HS_CI,
        stamp=e.next_round_stamp - 5 * e.spec.fusion_period,
    )
    before = e.counts["messages_late"]
    assert e.receive(msg) is None and e.counts["messages_late"] == before + 1
    assert isinstance(e.target_estimates()[0].mean, np.ndarray)
    assert not any(isinstance(m, TargetDetection) for m in e._early)


def test_an_hs_cf_round_waits_for_the_ack_of_our_message() -> None:
    """The next round's message is built on our CF copy, which absorbs the last message
    only when its ack arrives: a round that closed on the neighbour's message alone
    would open the next one with the ack still pending and degrade the link."""
    world = LinearWorld(
        WorldConfig(seed=1, duration=4.0, detection_period=0.5),
        [RobotSpec("r1", radius=6.0), RobotSpec("r2", radius=5.0, phase=2.0)],
        TARGETS,
    )
    ests = {
        name: RobotEstimator(
            EstimatorSpec(
                name,
                ("T1", "T2"),
                (LinkSpec(peer, MessageKind.HS_CF, ("T1",)),),
                dt=0.1,
                process_noise=world.model.q,
                prior_variance=25.0,
                prediction="conservative",
                fusion_period=0.5,
                max_poses=4,
            ),
            engine,
        )
        for name, peer, engine in (
            ("r1", "r2", LandmarkSmoother(world.prior("r1"))),
            ("r2", "r1", GpsLagFilter(world.prior("r2"), lag=4.0)),
        )
    }
    events = sorted(
        ((m.stamp, i, name, m) for name in ests for i, m in enumerate(world.stream(name))),
        key=lambda e: (e[0], e[2], e[1]),
    )
    for _, _, name, m in events:
        ests[name].ingest(m)
        if all(e.round_due() for e in ests.values()):
            break
    r1, r2 = ests["r1"], ests["r2"]
    assert r1.round_awaiting() == {}  # no round open
    to_r2 = [f for f in r1.open_round() if isinstance(f, FusionMessage)]
    to_r1 = [f for f in r2.open_round() if isinstance(f, FusionMessage)]
    assert r1.round_awaiting() == {"r2": MessageKind.HS_CF}
    ack_for_r2 = r1.receive(to_r1[0])  # r2's message fused, our ack not yet back
    assert ack_for_r2 is not None
    assert r1.round_awaiting() == {"r2": MessageKind.HS_CF} and not r1.round_complete()
    ack_for_r1 = r2.receive(to_r2[0])
    assert ack_for_r1 is not None and r1.receive(ack_for_r1) is None
    assert r1.round_complete() and r1.round_awaiting() == {}
    assert r2.round_awaiting() == {"r1": MessageKind.HS_CF}  # r2 still waits for its ack
    r2.receive(ack_for_r2)
    assert r2.round_complete()
    for e in (r1, r2):
        e.close_round()
        assert e.counts["rounds_missed"] == 0
        assert all(link.degraded is None for link in e.agent.links.values())
