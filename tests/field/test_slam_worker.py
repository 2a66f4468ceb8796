"""SLAM jobs in a worker process (field/slam_worker.py): order, identical outcomes,
errors reported, nothing left running."""

from __future__ import annotations

import os
import queue
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "slam"))
from lio_runs import config_for, stream

from estimation.slam.lidar_inertial import LidarInertialEngine
from field.journal import digest
from field.slam_worker import SlamJobWorker


class PidRunner:
    """A runner that says where it ran and fails on request (picklable)."""

    def run(self, job: int) -> tuple[int, int]:
        if job < 0:
            raise ValueError("bad job")
        return job, os.getpid()


def _worker(runner: object) -> tuple[SlamJobWorker, queue.Queue, queue.Queue]:
    outcomes: queue.Queue = queue.Queue()
    errors: queue.Queue = queue.Queue()
    worker = SlamJobWorker(runner)
    worker.wait_ready()
    worker.attach(outcomes.put, errors.put)
    return worker, outcomes, errors


def test_jobs_run_in_order_in_another_process_and_errors_are_reported() -> None:
    worker, outcomes, errors = _worker(PidRunner())
    try:
        for job in range(20):
            worker.submit(job)
        got = [outcomes.get(timeout=30) for _ in range(20)]
        assert [job for job, _ in got] == list(range(20))
        assert {pid for _, pid in got} != {os.getpid()} and len({pid for _, pid in got}) == 1
        worker.submit(-1)
        exc = errors.get(timeout=30)
        assert isinstance(exc, ValueError) and "bad job" in str(exc)
        assert worker.in_flight == 1
    finally:
        worker.close()
    pid = got[0][1]
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)  # the worker is gone


def test_a_job_submitted_before_its_outcome_has_a_place_is_refused() -> None:
    worker = SlamJobWorker(PidRunner())
    try:
        with pytest.raises(RuntimeError, match="before attach"):
            worker.submit(1)
        assert worker.submitted == 0
    finally:
        worker.close()


def test_keyframe_outcomes_from_the_worker_equal_in_process_ones() -> None:
    engine = LidarInertialEngine(config_for(3, defer_registration=True))
    jobs = []
    for m in stream(4.0, 3):
        engine.ingest(m)
        jobs += engine.take_jobs()
    assert len(jobs) >= 4
    local = engine.job_runner()
    assert local is not None
    expected = [local.run(job) for job in jobs]
    worker, outcomes, errors = _worker(engine.job_runner())
    try:
        for job in jobs:
            worker.submit(job)
        got = [outcomes.get(timeout=60) for _ in jobs]
    finally:
        worker.close()
    assert errors.empty()
    assert [digest(o) for o in got] == [digest(o) for o in expected]
    registered = [o for o in got if o.result is not None]
    assert len(registered) == len(jobs) - 1  # all but the first keyframe
    assert all(np.isfinite(o.result.covariance).all() for o in registered)
