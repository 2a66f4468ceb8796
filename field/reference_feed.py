"""The centralized reference's input, built while the robot runs (``logging.reference_inputs``).

Rebuilding the reference from a run log means reading and decoding every raw device byte
again after the run: about half of its CPU time (20 of 38 s for the default 120 s run,
ad hoc), and all of it after the run. The robot process has those values already: the
node hands every measurement it consumes, in its order, to ``ReferenceFeed.feed``, which
queues it to a worker process of its own. The worker feeds them to a
``ReferenceInputBuilder`` (a fresh full-history engine, registering keyframes in-line),
and when the robot stops it writes the result into the run directory
(``reference_input.pkl``, written whole or not at all), where ``field.reference.solve``
finds it.

The worker is a niced ``spawn`` process (started before the devices, as the SLAM job
worker is: its imports take a second or two), so the robot's own work wins the CPU; on a
busy machine it falls behind and catches up after the run (``close`` waits up to
``DRAIN_S``). Its CPU is not free: where the machine is saturated (the default fleet at
1.5x on 2 cores) it comes out of sim_hw's pace, and the run phase gets longer. Its queue
is unbounded: nothing is dropped, and a worker that died is noticed at the next batch (no
more values are queued) and reported by ``close``. Without a file the reference is
rebuilt from the log, as before: same values, same order, the same result
(tests/field/test_sim_e2e.py).
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import signal
from pathlib import Path
from typing import Any

from field.config import RobotConfig, SlamEngineName
from field.proc_stats import name_process

#: the live-built reference input, in the robot's run directory (``field.reference``)
REFERENCE_INPUT = "reference_input.pkl"
#: niceness added to the worker (below the SLAM job worker's: the robot's work first)
FEED_NICE = 10
#: seconds ``close`` waits for the worker to finish the queued values and write the file
#: (a service manager's stop timeout must allow for it: ``field run`` leaves it off)
DRAIN_S = 120.0
#: values per queue hand-over (about 0.2 s of the default robots' measurements)
BATCH = 64


def can_build(engine: SlamEngineName) -> bool:
    """Whether a fresh engine of this kind can be run for the reference (not ``lio_sam``,
    which is LIO-SAM itself, behind ROS 1)."""
    return engine is not SlamEngineName.LIO_SAM


def input_source(run_dir: Path) -> str:
    """Where ``field.reference.solve`` takes a robot's input from: ``live`` or ``log``."""
    return "live" if (run_dir / REFERENCE_INPUT).exists() else "log"


def _serve(inbox: Any, config: RobotConfig, out: str, nice: int) -> None:
    """The worker: build from the queued values until ``None``, then write ``out``.

    It ignores SIGINT and SIGTERM: a Ctrl-C or a service manager's stop reaches the
    whole process group, and the robot process, which stops it with the end of its
    values (or kills it), must not lose the input it is finishing."""
    from field.reference import ReferenceInputBuilder

    name_process("field-reference")
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if nice:
        os.nice(nice)
    builder = ReferenceInputBuilder(config)
    while (batch := inbox.get()) is not None:
        for value in batch:
            builder.add(value)
    result = builder.result()
    partial = Path(out + ".partial")
    with partial.open("wb") as f:
        pickle.dump(result, f, protocol=pickle.HIGHEST_PROTOCOL)
    partial.replace(out)


class ReferenceFeed:
    """The node's side: ``feed`` each consumed measurement, ``close`` once at the end."""

    def __init__(self, config: RobotConfig, out: Path, *, nice: int = FEED_NICE) -> None:
        out.unlink(missing_ok=True)  # a reused run directory: never an earlier run's input
        ctx = multiprocessing.get_context("spawn")  # the node has Zenoh and driver threads
        self._queue: Any = ctx.Queue()
        self._process = ctx.Process(
            target=_serve, args=(self._queue, config, str(out), nice), name="reference-feed"
        )
        self._process.start()
        self.out = out
        self.fed = 0
        self._batch: list[object] = []
        self._alive = True

    def feed(self, value: object) -> None:
        """Queue ``value`` for the worker (never blocks; nothing once the worker died).

        Values go in batches of ``BATCH``: one queue hand-over (a wake-up of the queue's
        writer thread, which takes the GIL) per batch, not per IMU sample."""
        if not self._alive:
            return
        self._batch.append(value)
        self.fed += 1
        if len(self._batch) >= BATCH:
            self._flush()

    def _flush(self) -> None:
        if not self._process.is_alive():  # a non-blocking waitpid: microseconds
            self._alive = False
        elif self._batch:
            self._queue.put(self._batch)
        self._batch = []

    def abort(self) -> None:
        """Stop the worker without a result (the robot did not start)."""
        self._alive = False
        self._process.kill()
        self._process.join(5.0)
        self._release_queue(worker_gone=True)

    def close(self, timeout: float = DRAIN_S) -> str | None:
        """Let the worker finish and write the file; what went wrong, or None."""
        if self._alive:
            self._flush()
        if self._alive:
            self._queue.put(None)
        self._process.join(timeout)
        problem = None
        if self._process.is_alive():
            self._process.kill()
            self._process.join(5.0)
            problem = f"not done within {timeout:g} s; killed"
        elif self._process.exitcode != 0:
            problem = f"worker exited with code {self._process.exitcode} (its traceback is above)"
        self._alive = False
        self._release_queue(worker_gone=problem is not None)
        if problem is not None:
            return f"reference input {self.out.name}: {problem}; rebuild it from the log"
        return None

    def _release_queue(self, *, worker_gone: bool) -> None:
        """Close the queue; when nobody reads the pipe any more, the values still queued
        are dropped (waiting for them to be written would wait forever)."""
        if worker_gone:
            self._queue.cancel_join_thread()
        self._queue.close()
        self._queue.join_thread()
