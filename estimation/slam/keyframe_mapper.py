"""Keyframe registration as a job: the lidar-inertial engine's slow step, runnable anywhere.

The lidar-inertial engine (lidar_inertial.py) decides a keyframe on the IMU prediction
and adds its node to the graph at once; what remains -- deskewing the sweep, placing
the recent keyframe clouds with their current estimates, GICP scan-to-map registration
(about 30 ms per keyframe on these machines, with the GIL held throughout: small_gicp
does not release it) -- is a ``KeyframeJob`` for a ``KeyframeMapper``. Its
``KeyframeOutcome`` (the registration, or why it failed) then enters the graph as the
``BetweenFactorPose3`` from the previous keyframe, measured against the previous
keyframe's estimate *when the job was made* (``reference``), so the factor does not
depend on when the outcome comes back.

Determinism. The mapper's state is the clouds of the recent keyframes it registered,
a function of the jobs it ran and their order; a job carries everything else (the
sweep, the IMU-predicted pose and body velocity, the current estimate of every recent
keyframe). Running the same jobs in the same order gives bit-identical outcomes
wherever they run: inline in the engine (``defer_registration`` off), in a worker
process (``field.slam_worker``), or in ``field replay``, which runs them where the
run's journal says their outcome was applied.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from estimation.slam.deskew import Sweep
from estimation.slam.lidar_registration import (
    FloatArray,
    LocalMap,
    RegistrationConfig,
    RegistrationError,
    RegistrationResult,
)


@dataclass(frozen=True)
class KeyframeState:
    """A recent keyframe's current estimate: pose ``T_map_body`` (4x4), body velocity."""

    index: int
    pose: FloatArray
    velocity: FloatArray


@dataclass(frozen=True)
class KeyframeJob:
    """Register keyframe ``keyframe`` (graph node index) against the recent keyframes.

    ``previous`` is the keyframe before it (``None`` for the first keyframe: its cloud
    only starts the map); ``reference`` that keyframe's pose estimate when the job was
    made; ``T_init`` and ``velocity`` the IMU prediction at the sweep start.
    """

    job_id: int
    keyframe: int
    previous: int | None
    reference: FloatArray
    T_init: FloatArray
    velocity: FloatArray
    sweep: Sweep
    recent: tuple[KeyframeState, ...]


@dataclass(frozen=True)
class KeyframeOutcome:
    """What a job gave: ``result`` (``None`` for the first keyframe or on failure, then
    ``error`` says why)."""

    job_id: int
    keyframe: int
    previous: int | None
    reference: FloatArray
    result: RegistrationResult | None
    error: str = ""


class KeyframeMapper:
    """Runs ``KeyframeJob`` s in order; keeps the recent keyframes' deskewed clouds."""

    def __init__(
        self,
        registration: RegistrationConfig | None = None,
        scan_resolution: float = 0.3,
        redeskew_velocity: float = 0.02,
    ) -> None:
        self.map = LocalMap(registration)
        self.scan_resolution = scan_resolution
        self.redeskew_velocity = redeskew_velocity
        self._sweeps: dict[int, Sweep] = {}

    def run(self, job: KeyframeJob) -> KeyframeOutcome:
        """Deskew, place the map, register (module docstring); never raises for bad data."""
        if job.previous is None:
            sweep, cloud = self._deskewed(job)
            self._store(job.keyframe, sweep, cloud)
            return self._outcome(job, None)
        try:
            result, sweep, cloud = self._register(job)
        except RegistrationError as exc:
            return self._outcome(job, None, str(exc))
        self._store(job.keyframe, sweep, cloud)
        return self._outcome(job, result)

    def probe(self, job: KeyframeJob) -> RegistrationResult:
        """What ``run`` would register for ``job``, without keeping its keyframe
        (``RegistrationError`` if it fails); the map is placed as ``run`` would."""
        return self._register(job)[0]

    def _deskewed(self, job: KeyframeJob) -> tuple[Sweep, FloatArray]:
        sweep = Sweep(job.sweep.stamp, job.sweep.pts, job.sweep.st, job.sweep.gyro)
        return sweep, sweep.cloud(job.velocity, self.scan_resolution)

    def _register(self, job: KeyframeJob) -> tuple[RegistrationResult, Sweep, FloatArray]:
        sweep, cloud = self._deskewed(job)
        self._place({s.index: s for s in job.recent})
        return self.map.register(cloud, job.T_init), sweep, cloud

    @staticmethod
    def _outcome(
        job: KeyframeJob, result: RegistrationResult | None, error: str = ""
    ) -> KeyframeOutcome:
        return KeyframeOutcome(job.job_id, job.keyframe, job.previous, job.reference, result, error)

    def _place(self, states: dict[int, KeyframeState]) -> None:
        """Forget stored keyframes the job no longer lists (too old), re-deskew those
        whose velocity estimate changed (the first one is deskewed with zero velocity
        until the graph knows better), and rebuild the map at the current estimates."""
        for kid in [k for k in self.map.keyframe_ids if k not in states]:
            self.map.remove_keyframe(kid)
            self._sweeps.pop(kid, None)
        for kid, sweep in self._sweeps.items():
            v = states[kid].velocity
            if np.linalg.norm(v - sweep.velocity) > self.redeskew_velocity:
                self.map.replace_keyframe(kid, sweep.cloud(v, self.scan_resolution))
        self.map.rebuild({kid: states[kid].pose for kid in self.map.keyframe_ids})

    def _store(self, keyframe: int, sweep: Sweep, cloud: FloatArray) -> None:
        self.map.add_keyframe(keyframe, cloud)
        self._sweeps[keyframe] = sweep
        for kid in [k for k in self._sweeps if k not in self.map.keyframe_ids]:
            del self._sweeps[kid]
