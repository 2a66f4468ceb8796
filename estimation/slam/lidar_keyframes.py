"""The lidar-inertial engine's keyframe registrations: made into jobs, applied as factors.

A keyframe's node is in the graph once it is decided (lidar_scans.py); its
registration is a ``KeyframeJob`` (keyframe_mapper.py). ``KeyframeJobs`` numbers the
jobs, lists the recent keyframes' current estimates in each, runs a job at once in
its own mapper (inline) or keeps it for whoever takes it (``defer``: the field
runtime's worker process, ``field replay``), and applies an outcome as a
``BetweenFactorPose3`` from the previous keyframe, measured against that keyframe's
estimate when the job was made, with the fit's covariance times the engine's
``noise_inflation``. A failed registration leaves its keyframe on the IMU (and wheel)
edges and out of the map.
"""

from __future__ import annotations

from collections import deque

import gtsam
import numpy as np
from gtsam.symbol_shorthand import X

from estimation.slam.deskew import Sweep
from estimation.slam.imu_chain import Node
from estimation.slam.inertial_graph import InertialGraph
from estimation.slam.keyframe_mapper import (
    KeyframeJob,
    KeyframeMapper,
    KeyframeOutcome,
    KeyframeState,
)
from estimation.slam.lidar_inertial_config import LioConfig
from estimation.slam.lidar_registration import RegistrationResult


class KeyframeJobs:
    """Registration jobs of one engine (module docstring)."""

    def __init__(self, config: LioConfig, states: InertialGraph) -> None:
        self.config = config
        self.states = states
        self._mapper = self.new_mapper()
        self._next_id = 0
        self._to_take: list[KeyframeJob] = []
        self._pending: dict[int, KeyframeJob] = {}
        #: keyframes registered or in flight, newest last (what a job lists)
        self._recent: deque[int] = deque(maxlen=2 * config.registration.local_map_keyframes)
        self.failures = 0
        self.last_error = ""

    @property
    def pending(self) -> int:
        return len(self._pending)

    def new_mapper(self) -> KeyframeMapper:
        cfg = self.config
        return KeyframeMapper(cfg.registration, cfg.scan_resolution, cfg.redeskew_velocity)

    def job(
        self,
        keyframe: int,
        previous: Node | None,
        nav: gtsam.NavState,
        sweep: Sweep,
        job_id: int = -1,
    ) -> KeyframeJob:
        """The job for keyframe node ``keyframe`` as it would be made now."""
        return KeyframeJob(
            job_id,
            keyframe,
            None if previous is None else previous.index,
            self.states.value("x", previous.index).matrix() if previous else np.eye(4),
            nav.pose().matrix(),
            nav.attitude().unrotate(nav.velocity()),
            sweep,
            tuple(self._state(i) for i in self._recent),
        )

    def probe(self, nav: gtsam.NavState, sweep: Sweep, previous: Node) -> RegistrationResult:
        """What a keyframe at ``sweep`` would register now; changes nothing the engine
        uses (``RegistrationError`` if it fails)."""
        return self._mapper.probe(self.job(-1, previous, nav, sweep))

    def submit(self, node: Node, previous: Node | None, nav: gtsam.NavState, sweep: Sweep) -> None:
        """Register keyframe ``node`` (after ``previous``; ``None``: the first keyframe)."""
        job = self.job(node.index, previous, nav, sweep, self._next_id)
        self._next_id += 1
        self._recent.append(node.index)
        if self.config.defer_registration:
            self._to_take.append(job)
            self._pending[job.job_id] = job
            self.states.commit()
        else:  # the node and its registration factor in one update
            self._apply(self._mapper.run(job))

    def _state(self, index: int) -> KeyframeState:
        pose = self.states.value("x", index)
        velocity = pose.rotation().unrotate(self.states.value("v", index))
        return KeyframeState(index, pose.matrix(), velocity)

    def oldest_pinned(self) -> float:
        """Stamp of the oldest node a later job may list or a job in flight refers to
        (``inf`` if none): the graph's sliding window keeps it."""
        indices = set(self._recent)
        for job in self._pending.values():
            indices.update(i for i in (job.keyframe, job.previous) if i is not None)
        nodes = self.states.chain.by_index
        return min((nodes[i].stamp for i in indices if i in nodes), default=np.inf)

    def take(self) -> list[KeyframeJob]:
        jobs, self._to_take = self._to_take, []
        return jobs

    def finish(self, outcome: KeyframeOutcome) -> None:
        """Apply the outcome of a job in flight (``KeyError`` if it is not one)."""
        job = self._pending.get(outcome.job_id)
        if job is None or job.keyframe != outcome.keyframe:
            raise KeyError(f"job {outcome.job_id} for keyframe {outcome.keyframe}")
        del self._pending[outcome.job_id]
        self._apply(outcome)

    def _apply(self, outcome: KeyframeOutcome) -> None:
        reg, previous = outcome.result, outcome.previous
        if previous is not None and reg is None:
            self.failures += 1
            self.last_error = outcome.error
            if outcome.keyframe in self._recent:
                self._recent.remove(outcome.keyframe)
        if previous is None or reg is None:
            self.states.commit()  # whatever the batch holds (inline: the keyframe's node)
            return
        self.last_error = ""
        T_reg = gtsam.Pose3(reg.T_map_body)
        noise = gtsam.noiseModel.Gaussian.Covariance(self.config.noise_inflation * reg.covariance)
        between = gtsam.Pose3(outcome.reference).between(T_reg)
        self.states.batch.add(
            gtsam.BetweenFactorPose3(X(previous), X(outcome.keyframe), between, noise)
        )
        self.states.commit()
