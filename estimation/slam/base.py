"""The ``SlamEngine`` interface: what the tracking module may ask of any SLAM algorithm.

Paper section III, steps 2-8: the tracking module asks the SLAM module for the
marginal over the robot positions at which targets were seen (``pose_marginal``),
and later sends pose information back as one factor (``add_pose_factor``).
Engines differ between robots (that is the heterogeneity); the tracking module
sees only this interface.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any

from estimation.types import PoseEstimate, PoseFactor


class SlamError(RuntimeError):
    """A SLAM engine cannot answer a request (e.g. a stamp before its first pose)."""


class SlamEngine(ABC):
    """One robot's SLAM algorithm.

    Contract (checked by a contract test run against every engine):
    - ``ingest`` consumes measurements in stamp order and returns whether the
      engine used the measurement (an engine without lidar ignores scans);
    - ``pose_marginal(stamps)`` returns the *joint* marginal over the world-frame
      planar positions at ``stamps`` in information form, creating pose nodes at
      stamps where none exist;
    - ``add_pose_factor(factor)`` adds the tracking module's information exactly
      once, as one factor over the named stamps;
    - ``pose(stamp)`` returns the current estimate at a stamp already ingested;
      it is read-only (creates no node, changes no later answer);
    - ``horizon()`` is the newest stamp ``s`` for which ``pose_marginal([s])`` and
      ``add_pose_factor`` over ``s`` can be answered from the data ingested so far;
      ``-inf`` before the engine can answer anything; it never decreases and depends
      only on what was ingested (no clock). A caller holding a request until
      ``horizon() >= s`` is never refused for lack of data;
    - ``earliest()`` is the oldest stamp it still answers for (an engine with a
      sliding window forgets older states; the tracking module lets go of poses
      before it).
    """

    name: str = "slam"

    @abstractmethod
    def ingest(self, measurement: Any) -> bool:
        """Consume one measurement; return ``True`` if the engine used it."""

    @abstractmethod
    def pose_marginal(self, stamps: Sequence[float]) -> PoseFactor:
        """Joint marginal over positions at ``stamps`` (information form, eq. 5's SLAM term)."""

    @abstractmethod
    def add_pose_factor(self, factor: PoseFactor) -> None:
        """Add pose information from the tracking module (paper step 8)."""

    @abstractmethod
    def pose(self, stamp: float) -> PoseEstimate:
        """Current estimate of the pose at ``stamp``."""

    def horizon(self) -> float:
        """Newest stamp the engine can answer for (see the class docstring)."""
        raise NotImplementedError(
            f"{type(self).__name__} does not report horizon(): implement it (the newest "
            "stamp pose_marginal can answer from the data ingested so far)"
        )

    def earliest(self) -> float:
        """Oldest stamp the engine can still answer for (default ``-inf``: it keeps its
        whole history; an engine with a sliding window moves it forward)."""
        return -math.inf

    # Deferred work. An engine may leave a slow step of ``ingest`` (the lidar-inertial
    # engine's keyframe registration) as *jobs*: picklable values with an integer
    # ``job_id``, run in order by one runner from ``job_runner()`` (``runner.run(job)``,
    # a pure function of the jobs run before), the outcome handed back with
    # ``finish_job`` whenever it is ready. The same jobs in the same order give the
    # same outcomes wherever the runner runs (a worker process live, in-line in replay).
    def take_jobs(self) -> list[Any]:
        """Jobs made since the last call, oldest first (default: the engine defers none)."""
        return []

    def job_runner(self) -> Any:
        """A fresh runner for this engine's jobs (``None`` when it defers none)."""
        return None

    def finish_job(self, outcome: Any) -> None:
        """Apply a job's outcome (``SlamError`` if no such job is in flight)."""
        raise SlamError(f"{type(self).__name__} defers no jobs")

    def trajectory(self) -> list[PoseEstimate]:
        """The estimated trajectory at the engine's own pose nodes (for publishing)."""
        return []

    def health(self) -> dict[str, float | int | str]:
        """Counters and flags describing the engine's state (degradation, sizes)."""
        return {}
