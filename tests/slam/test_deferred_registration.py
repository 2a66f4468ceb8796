"""Deferred keyframe registration (keyframe_mapper.py, lidar_keyframes.py).

With ``defer_registration`` the engine adds a keyframe's node when it decides the
keyframe and leaves the registration as a job; whoever runs the jobs (the field
runtime's worker process, ``field replay``) hands the outcomes back with
``finish_job``. These tests run the jobs with the engine's ``job_runner()`` in this
process, immediately or several measurements late, on the synthetic room.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest
from lio_runs import TRAJ, config_for, stream
from synthetic_lidar import truth_pose

from estimation.slam.base import SlamError
from estimation.slam.keyframe_mapper import KeyframeOutcome
from estimation.slam.lidar_inertial import LidarInertialEngine

DURATION, SEED = 6.0, 3


def _run(delay: int | None) -> tuple[LidarInertialEngine, list[KeyframeOutcome]]:
    """Inline (``delay`` None) or deferred, each outcome applied ``delay`` measurements
    after its job was made."""
    engine = LidarInertialEngine(config_for(SEED, defer_registration=delay is not None))
    runner = engine.job_runner()
    waiting: deque[tuple[int, object]] = deque()
    outcomes: list[KeyframeOutcome] = []
    for n, m in enumerate(stream(DURATION, SEED)):
        engine.ingest(m)
        for job in engine.take_jobs():
            assert runner is not None
            waiting.append((n + (delay or 0), job))
        while waiting and waiting[0][0] <= n:
            outcome = runner.run(waiting.popleft()[1])
            outcomes.append(outcome)
            engine.finish_job(outcome)
    return engine, outcomes


def _positions(engine: LidarInertialEngine) -> dict[float, np.ndarray]:
    return {round(p.stamp, 6): np.asarray(p.position) for p in engine.trajectory()}


def _ate(engine: LidarInertialEngine) -> float:
    err = [np.linalg.norm(p.position - truth_pose(TRAJ, p.stamp)[0]) for p in engine.trajectory()]
    return float(np.sqrt(np.mean(np.square(err))))


@pytest.fixture(scope="module")
def inline() -> LidarInertialEngine:
    engine, outcomes = _run(None)
    assert outcomes == []  # nothing deferred
    assert engine.take_jobs() == [] and engine.job_runner() is None
    return engine


def test_deferred_at_once_matches_inline(inline: LidarInertialEngine) -> None:
    deferred, outcomes = _run(0)
    h_inline, h_deferred = inline.health(), deferred.health()
    assert h_deferred["keyframes"] == h_inline["keyframes"] >= 5
    assert len(outcomes) == h_deferred["keyframes"]
    assert h_deferred["registration_pending"] == 0
    assert h_deferred["registration_failures"] == h_inline["registration_failures"] == 0
    a, b = _positions(inline), _positions(deferred)
    assert a.keys() == b.keys()
    # the same factors; only iSAM2's update split differs (node, then its factor)
    assert max(np.abs(a[s] - b[s]).max() for s in a) < 1e-6  # measured: 2e-14


def test_late_outcomes_are_applied_and_keep_the_trajectory(inline: LidarInertialEngine) -> None:
    late, outcomes = _run(25)  # 25 measurements ~ 0.1 s at 200 Hz IMU + scans
    health = late.health()
    assert health["registration_pending"] == health["keyframes"] - len(outcomes) >= 0
    assert all(o.result is not None for o in outcomes if o.previous is not None)
    assert late.health()["keyframes"] == inline.health()["keyframes"]
    assert _ate(late) < 0.05
    assert abs(_ate(late) - _ate(inline)) < 0.01


def test_same_jobs_same_order_give_identical_outcomes() -> None:
    _, first = _run(25)
    _, second = _run(25)
    assert len(first) == len(second)
    for a, b in zip(first, second, strict=True):
        assert a.job_id == b.job_id and a.keyframe == b.keyframe
        if a.result is not None:
            assert b.result is not None
            assert np.array_equal(a.result.T_map_body, b.result.T_map_body)
            assert np.array_equal(a.result.covariance, b.result.covariance)


def test_unknown_outcome_is_refused_and_changes_nothing() -> None:
    engine = LidarInertialEngine(config_for(SEED, defer_registration=True))
    runner = engine.job_runner()
    assert runner is not None
    jobs = []
    for m in stream(2.0, SEED):
        engine.ingest(m)
        jobs += engine.take_jobs()
    assert len(jobs) >= 2
    first = runner.run(jobs[0])
    engine.finish_job(first)
    before = engine.health()
    with pytest.raises(SlamError, match="in flight"):
        engine.finish_job(first)  # applied already
    with pytest.raises(SlamError, match="not a keyframe outcome"):
        engine.finish_job("registration")
    after = engine.health()
    assert after == before
    assert after["registration_pending"] == len(jobs) - 1
