"""SLAM's deferred jobs in a worker process, off the robot node's estimator thread.

The lidar-inertial engine's keyframe registration (deskew, map, GICP; about 30 ms on
these machines, longer under load) holds the GIL the whole time: run on the estimator
thread it delayed every detection that arrived meanwhile. Here the jobs
(``SlamEngine.take_jobs``) go, in order, to one worker process that holds the engine's
``job_runner()``; each outcome comes back through ``on_outcome`` (called on an
executor thread: the node queues it as an event, journals where it applied it, and
``field replay`` runs the same job at that point in-line, with the same result).

The worker is a ``spawn`` process (the node has Zenoh and driver threads: no fork)
started before the robot's devices are opened (``field.run``: its imports take a second
or two, during which a device's socket would fill with data nobody reads), and niced
by ``WORKER_NICE`` so that, on a busy machine, the estimator thread wins the CPU over
registrations. A job that raises, or a worker that
dies, is reported through ``on_error``: the node stops, visibly.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any

from field.proc_stats import name_process

#: niceness added to the worker (registrations yield the CPU to the estimator thread)
WORKER_NICE = 5

_runner: Any = None


def _install(runner: Any, nice: int) -> None:
    global _runner
    name_process("field-slam")
    _runner = runner
    if nice:
        os.nice(nice)


def _run(job: Any) -> Any:
    return _runner.run(job)


def _ready() -> bool:
    return _runner is not None


class SlamJobWorker:
    """One worker process running one runner's jobs in submission order."""

    def __init__(
        self,
        runner: Any,
        *,
        nice: int = WORKER_NICE,
    ) -> None:
        self._on_outcome: Callable[[Any], None] | None = None
        self._on_error: Callable[[BaseException], None] | None = None
        self._pool = ProcessPoolExecutor(
            max_workers=1,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_install,
            initargs=(runner, nice),
        )
        self.submitted = 0
        self.completed = 0
        self._closed = False

    def wait_ready(self, timeout: float = 60.0) -> None:
        """Start the worker now (imports take a second or two) rather than at the first job."""
        self._pool.submit(_ready).result(timeout)

    def attach(
        self, on_outcome: Callable[[Any], None], on_error: Callable[[BaseException], None]
    ) -> None:
        """Where outcomes and errors go (called on an executor thread); before any job."""
        self._on_outcome, self._on_error = on_outcome, on_error

    def submit(self, job: Any) -> None:
        if self._on_outcome is None:
            raise RuntimeError("SlamJobWorker.submit before attach(): its outcome would be lost")
        self.submitted += 1
        self._pool.submit(_run, job).add_done_callback(self._done)

    def _done(self, future: Future[Any]) -> None:
        if future.cancelled() or self._closed:
            return
        assert self._on_outcome is not None and self._on_error is not None  # submit checked
        exc = future.exception()
        if exc is not None:
            self._on_error(exc)
            return
        self.completed += 1
        self._on_outcome(future.result())

    @property
    def in_flight(self) -> int:
        return self.submitted - self.completed

    def close(self) -> None:
        """Stop taking outcomes, drop queued jobs, end the worker (waits for a running one)."""
        self._closed = True
        self._pool.shutdown(wait=True, cancel_futures=True)
