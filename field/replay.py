"""``field replay``: re-run a robot's estimator from its run log, exactly.

The run log holds the raw bytes every driver received (``/<robot>/raw/<device>/<ch>``)
and the estimator's input journal (``/<robot>/journal``). Replay rebuilds the same
drivers in replay mode (they re-decode the bytes with the recorded stamps: the same
measurements, bit for bit), builds the estimator from the recorded config, start
stamp and epoch, and feeds it what the journal says in the order it says: the
device's n-th measurement, a recorded link frame, a round closing, a peer restart.
Fusion rounds open exactly when the estimator says they are due, as live. SLAM's
deferred jobs (the lidar-inertial keyframe registrations the live node ran in a
worker process) are run here, in the order they were made, where the journal says
their outcome was applied. The target
estimates after every closed round are compared with the recorded ones.

``slam.engine: lio_sam``: LIO-SAM's outputs were recorded raw as device ``lio_sam`` and
are fed in journal order like any device's; the engine sends nothing, no ROS is used.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from estimation.fusion.wire import decode
from estimation.slam.base import SlamEngine
from estimation.types import TargetDetection
from field.bridge_ros1 import replay_lio_sam
from field.code_identity import code_differences, code_identity
from field.config import RobotConfig, SlamEngineName, load_robot_config
from field.devices import Driver, replay_device
from field.engines import make_slam_engine, unrecorded_params
from field.estimator import RobotEstimator
from field.inputs import MEASUREMENTS
from field.journal import (
    CLOSE_ROUND,
    FRAME,
    JOB,
    MEASUREMENT,
    RELEASE,
    RESTART,
    belief_digest,
    digest,
)
from field.outputs import Outputs
from field.recorder import read_log, read_metadata, read_topics
from field.run import estimator_spec


class ReplayError(RuntimeError):
    """A run directory that cannot be replayed; names what is missing or inconsistent."""


@dataclass
class ReplayResult:
    estimates: list[tuple[float, str, np.ndarray, np.ndarray]] = field(default_factory=list)
    recorded: list[tuple[float, str, np.ndarray, np.ndarray]] = field(default_factory=list)
    events: int = 0
    #: journal positions of round closes where the replayed belief differs from live
    diverged: list[int] = field(default_factory=list)
    #: the replayed SLAM engine's ``health()`` after the last event
    slam_health: dict[str, Any] = field(default_factory=dict)
    #: engine parameters the run's config.yaml does not record (a run directory from
    #: before they were recorded): replayed with today's defaults, which may differ
    defaulted: list[str] = field(default_factory=list)
    #: how the code replaying differs from the code that recorded the run
    #: (:func:`field.code_identity.code_differences`; empty: the same code)
    code_changes: list[str] = field(default_factory=list)

    def max_difference(self) -> float:
        """Largest |Δ| over all recorded vs replayed target states and covariances."""
        if len(self.estimates) != len(self.recorded):
            return float("inf")
        worst = 0.0
        for (t1, id1, m1, c1), (t2, id2, m2, c2) in zip(self.estimates, self.recorded, strict=True):
            if id1 != id2 or abs(t1 - t2) > 1e-9:
                return float("inf")
            worst = max(worst, float(np.abs(m1 - m2).max()), float(np.abs(c1 - c2).max()))
        return worst


class Measurements:
    """A replayed driver's measurements (values of ``kinds``), addressable by the live
    reader's index; anything else it yields (device status) is skipped, as live."""

    def __init__(self, driver: Driver, kinds: tuple[type, ...] = MEASUREMENTS) -> None:
        self._driver = driver
        self._kinds = kinds
        self._next = 0

    def get(self, index: int) -> Any:
        while True:
            value = self._driver.recv(0.0)
            if value is None:
                raise ReplayError(f"recording ended before measurement {index}")
            if not isinstance(value, self._kinds):
                continue
            current, self._next = self._next, self._next + 1
            if current == index:
                return value
            if current > index:
                raise ReplayError(f"measurement {index} was already passed")


def device_of(devices: dict[str, Measurements], name: str, log: Path) -> Measurements:
    """The replayed device ``name``; a clear error when the log holds none of its bytes."""
    try:
        return devices[name]
    except KeyError:
        raise ReplayError(
            f"{log}: the journal uses device {name!r} but the log has no raw frames for it "
            f"(was logging.record_raw false?); it cannot be replayed"
        ) from None


@dataclass(frozen=True)
class Recording:
    """What replay needs of one robot's log, read in one pass: the raw frames per device
    (channel, stamp, bytes; in the order received) and the journal entries."""

    frames: dict[str, list[tuple[str, float, bytes]]]
    journal: list[Any]


def recording(log: Path, robot: str) -> Recording:
    prefix, journal_topic = f"/{robot}/raw/", f"/{robot}/journal"
    topics = {t for t in read_topics(log) if t.startswith(prefix)} | {journal_topic}
    frames: dict[str, list[tuple[str, float, bytes]]] = defaultdict(list)
    entries: list[Any] = []
    for m in read_log(log, topics, file_order=True):
        if m.topic == journal_topic:
            entries.append(m.message)
        else:
            device, _, channel = m.topic[len(prefix) :].partition("/")
            frames[device].append((channel, float(m.message.stamp_s), bytes(m.message.data)))
    return Recording(dict(frames), entries)


def replayed_device(kind: str, frames: list[tuple[str, float, bytes]], robot: str) -> Measurements:
    """The measurements of a recorded device; ``lio_sam`` is LIO-SAM's outputs (their ROS 1
    bytes, decoded without ROS: ``bridge.ros1.lio_sam_outputs``)."""
    from bridge.ros1.lio_sam_outputs import LIO_SAM_DEVICE, LIO_SAM_OUTPUTS, LioSamRecording

    if kind == LIO_SAM_DEVICE:
        return Measurements(LioSamRecording(frames), LIO_SAM_OUTPUTS)
    return Measurements(replay_device(kind, frames, robot))


def replayed_engine(config: RobotConfig) -> SlamEngine:
    """The run's SLAM engine; ``lio_sam`` without ROS (it sends nothing; its inputs from
    LIO-SAM are the recorded device ``lio_sam``)."""
    if config.slam.engine is SlamEngineName.LIO_SAM:
        return replay_lio_sam(config.slam)
    return make_slam_engine(config.slam)


def _run_job(runner: Any, jobs: dict[int, Any], job_id: int, fingerprint: bytes, log: Path) -> Any:
    """Run SLAM job ``job_id`` where live applied its outcome (jobs run in the order they
    were made, as in the live worker, so the runner's state is the live one)."""
    job = jobs.pop(job_id, None)
    if runner is None or job is None:
        raise ReplayError(f"{log}: the journal applies SLAM job {job_id}, which replay never made")
    outcome = runner.run(job)
    if fingerprint and fingerprint != digest(outcome):
        raise ReplayError(f"{log}: SLAM job {job_id} gives another outcome than live")
    return outcome


#: journal entries between two calls of ``replay``'s ``progress``
PROGRESS_EVERY = 2000


def replay(
    run_dir: str | Path, progress: Callable[[int, int], None] | None = None
) -> ReplayResult:
    """Re-run the robot of ``run_dir`` from its log (module docstring); ``progress``:
    called with (journal entries done, entries in all) every ``PROGRESS_EVERY`` entries
    and at the end."""
    run_dir = Path(run_dir)
    log = run_dir / "run.mcap"
    if not log.exists():
        raise ReplayError(f"{run_dir}: no run.mcap")
    config = load_robot_config(run_dir / "config.yaml")
    metadata = read_metadata(log)
    info = metadata.get("run")
    if info is None:
        raise ReplayError(f"{log}: no 'run' metadata (start stamp, epoch)")
    spec = estimator_spec(config, float(info["start"]), int(info["epoch"]))
    estimator = RobotEstimator(spec, replayed_engine(config))
    recorded = recording(log, config.id)
    devices = {k: replayed_device(k, v, config.id) for k, v in recorded.frames.items()}
    outputs = Outputs(config.id)  # no log, no Zenoh: the same calls into the estimator
    result = ReplayResult()
    result.defaulted = unrecorded_params(config.slam, run_dir / "config.yaml")
    result.code_changes = code_differences(metadata.get("code"), code_identity())
    for m in read_log(log, {f"/{config.id}/targets"}):
        msg = m.message
        result.recorded.append(
            (
                m.log_time,
                msg.target_id,
                np.asarray(msg.state),
                np.asarray(msg.covariance).reshape(4, 4),
            )
        )
    runner = estimator.slam.job_runner()
    jobs: dict[int, Any] = {}  # made by SLAM, not yet applied
    total = len(recorded.journal)
    for entry in recorded.journal:
        result.events += 1
        if progress is not None and result.events % PROGRESS_EVERY == 0:
            progress(result.events, total)
        if entry.kind == MEASUREMENT:
            value = device_of(devices, entry.source, log).get(int(entry.index))
            if len(entry.data) and bytes(entry.data) != digest(value):
                raise ReplayError(
                    f"{entry.source} measurement {entry.index} re-decodes differently from "
                    f"the live one ({type(value).__name__} at {value.stamp:.6f} s)"
                )
            estimator.ingest(value, release=not isinstance(value, TargetDetection))
        elif entry.kind == RELEASE:
            estimator.release()
        elif entry.kind == FRAME:
            estimator.receive(decode(bytes(entry.data)))
        elif entry.kind == CLOSE_ROUND:
            if len(entry.data) and bytes(entry.data) != belief_digest(estimator.tracking.belief):
                result.diverged.append(result.events)
            estimator.close_round()
            outputs.estimates(0.0, estimator)  # as live: it also asks SLAM for the pose
            for est in estimator.target_estimates():
                result.estimates.append((est.stamp, est.target_id, est.mean, est.covariance))
        elif entry.kind == RESTART:
            estimator.peer_restarted(entry.source, int(entry.index))
        elif entry.kind == JOB:
            estimator.finish_job(_run_job(runner, jobs, int(entry.index), bytes(entry.data), log))
        while estimator.round_due():
            estimator.open_round()
        jobs.update((job.job_id, job) for job in estimator.take_jobs())
    result.slam_health = dict(estimator.slam.health())
    if progress is not None:
        progress(result.events, total)
    return result
