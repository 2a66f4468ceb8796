"""After-detection estimates (issue 5): published as soon as detections are processed,
without changing any estimate, and invisible to ``field replay``. (That they precede
their round's close holds for detections present when the round opens, but not for
one that arrives after its round: a live-timing property, measured by
benchmarks/field.py rather than asserted here.)"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from estimation.slam.linear import LandmarkSmoother
from estimation.testbed.world import LinearWorld, RobotSpec, TargetSpec, WorldConfig
from estimation.types import TargetDetection
from field.cli import main
from field.estimator import MAX_RELEASED, EstimatorSpec, RobotEstimator
from field.journal import belief_digest

TARGETS = [
    TargetSpec("T1", (2.0, 0.3, 1.0, 0.1), (0.2, 0.1), 0.5),
    TargetSpec("T2", (-3.0, -0.2, 2.0, 0.3), (0.0, 0.3), 0.2),
]


def _estimator(world: LinearWorld) -> RobotEstimator:
    spec = EstimatorSpec(
        "r1", ("T1", "T2"), dt=0.1, process_noise=world.model.q, prior_variance=25.0,
        prediction="filter", fusion_period=1.0, max_poses=4,
    )  # fmt: skip
    return RobotEstimator(spec, LandmarkSmoother(world.prior("r1")))


def _fast_output(est: RobotEstimator, closed: int, seen: list[tuple[int, TargetDetection]]) -> None:
    """What the node does after each event: take the released detections, read estimates."""
    released = est.take_released()
    seen += [(closed, det) for det in released]
    if released:
        ids = list(dict.fromkeys(d.target_id for d in released))
        for t in est.target_estimates(ids):
            assert t.stamp == pytest.approx(est.tracking.time)
            mean, cov = est.tracking.target_estimate(t.target_id)
            assert np.array_equal(t.mean, mean) and np.array_equal(t.covariance, cov)


def test_released_detections_are_read_without_changing_the_estimates() -> None:
    world = LinearWorld(WorldConfig(seed=3, duration=6.0), [RobotSpec("r1", radius=6.0)], TARGETS)
    reader, twin = _estimator(world), _estimator(world)  # twin: as replay, never reads
    seen: list[tuple[int, TargetDetection]] = []  # (rounds closed when released, detection)
    closed = 0
    for m in world.stream("r1"):
        reader.ingest(m)
        twin.ingest(m)
        _fast_output(reader, closed, seen)
        for est in (reader, twin):
            while est.round_due():
                est.open_round()
                est.close_round()
                closed += est is reader
        _fast_output(reader, closed, seen)
    assert len(seen) == reader.counts["detections_used"] >= 5
    for closed_before, det in seen:  # out before the round that includes it closed
        its_round = max(0, math.ceil(det.stamp / 1.0 - 1e-9) - 1)  # round k at (k + 1) s
        assert closed_before <= its_round, (closed_before, det)
    assert closed >= 5
    assert belief_digest(reader.tracking.belief) == belief_digest(twin.tracking.belief)
    assert len(twin.take_released()) == min(len(seen), MAX_RELEASED)  # bounded when unread


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("fast") / "run"
    assert main(["sim", "--duration", "10", "--run-dir", str(out), "--no-reference"]) == 0
    return out


def test_replay_stays_exact_with_after_detection_estimates(run_dir: Path) -> None:
    out = run_dir.parent / "replay.json"
    assert main(["replay", str(run_dir / "husky1"), "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["identical"] and report["estimates"] == report["recorded"] > 10
