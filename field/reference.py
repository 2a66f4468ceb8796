"""The centralized reference of a fleet run, rebuilt from what each robot measured.

Each robot's measurements, in the order its estimator consumed them, go to a *fresh*
SLAM engine of the configured kind (every node kept, every keyframe registered in-line)
that never receives the tracking module's pose factors (those carry fused target
information and would count it twice); its detections are collected
(:class:`ReferenceInputBuilder`). One batch problem over all robots' SLAM factors and
all detections (``estimation.slam.reference``) then gives the centralized target
estimates on the tracking grid: the yardstick each robot's decentralized estimates are
scored against (``rmse_vs_centralized`` in the summary).

Where the measurements come from:

- *live* (``logging.reference_inputs``, which ``field sim`` sets): the robot process
  feeds every value it consumes to a builder in a worker process of its own
  (``field.reference_feed``) and writes the result, ``reference_input.pkl``, into its
  run directory when it stops;
- *from the log* otherwise (or ``from_logs=True``): the raw device bytes are re-decoded
  by the robot's drivers (``field.replay``) and fed in the recorded order. Same values,
  same order, same engine: the same input (tests/field/test_sim_e2e.py), at the cost of
  reading and decoding everything again after the run (about half of the reference's
  CPU time: ``field.reference_feed``).
"""

from __future__ import annotations

import os
import pickle
import sys
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from estimation.slam.base import SlamError
from estimation.slam.reference import CentralizedReference, RobotInput, TargetModel
from estimation.types import TargetDetection
from field.config import RobotConfig, load_robot_config
from field.devices import replay_device
from field.engines import make_slam_engine
from field.journal import MEASUREMENT
from field.reference_feed import REFERENCE_INPUT
from field.replay import Measurements, device_of, recording

#: (input, tracking dt, tracking process noise): what :func:`solve` needs of one robot
RobotReference = tuple[RobotInput, float, float]


class ReferenceInputBuilder:
    """One robot's reference input, one consumed measurement at a time."""

    def __init__(self, config: RobotConfig) -> None:
        self._config = config
        self._engine = make_slam_engine(config.slam, full_history=True)  # every detection's pose
        self._detections: list[TargetDetection] = []
        self.rejected = 0  # measurements the engine refused (``SlamError``), as live

    def add(self, value: object) -> None:
        """A measurement as the estimator consumed it: detections are kept, the rest goes
        to the engine; one it refuses is skipped and counted, as the robot's estimator
        does (``RobotEstimator.ingest``)."""
        if isinstance(value, TargetDetection):
            self._detections.append(value)
            return
        try:
            self._engine.ingest(value)
        except SlamError:
            self.rejected += 1

    def result(self) -> RobotReference:
        """The engine's graph with nodes at the detection stamps it covers, and those
        detections."""
        engine, config = self._engine, self._config
        stamps = [s.stamp for s in engine.trajectory()]
        first, last = (min(stamps), max(stamps)) if stamps else (0.0, -1.0)
        usable = [d for d in self._detections if first <= d.stamp <= last]  # where SLAM has data
        export = engine.export_graph(sorted({d.stamp for d in usable}))  # type: ignore[attr-defined]
        tracking = config.tracking
        if self.rejected:
            print(
                f"reference input of {config.id}: its engine refused {self.rejected} "
                "measurements (skipped, as the robot's estimator did)",
                file=sys.stderr,
            )
        return RobotInput(config.id, export, usable), tracking.dt_s, tracking.process_noise


def robot_input(run_dir: Path) -> RobotReference:
    """One robot's reference input from its run log (raw bytes re-decoded)."""
    config = load_robot_config(run_dir / "config.yaml")
    log = run_dir / "run.mcap"
    builder = ReferenceInputBuilder(config)
    recorded = recording(log, config.id)
    devices = {
        kind: Measurements(replay_device(kind, frames, config.id))
        for kind, frames in recorded.frames.items()
    }
    for entry in recorded.journal:
        if entry.kind == MEASUREMENT:
            builder.add(device_of(devices, entry.source, log).get(int(entry.index)))
    return builder.result()


def saved_input(run_dir: Path) -> RobotReference | None:
    """The robot's live-built input (``REFERENCE_INPUT``), if its process wrote one."""
    path = run_dir / REFERENCE_INPUT
    if not path.exists():
        return None
    with path.open("rb") as f:
        saved = pickle.load(f)  # written by this robot's own process (field.reference_feed)
    if not (isinstance(saved, tuple) and len(saved) == 3 and isinstance(saved[0], RobotInput)):
        raise ValueError(f"{path}: not a reference input (delete it to rebuild from the log)")
    return saved


def solve(
    run_dir: Path, robots: list[str], workers: int | None = None, *, from_logs: bool = False
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Centralized target means on the grid: id -> (times, means [K, 4]).

    A robot's live-built input is used where its run directory has one (unless
    ``from_logs``); the other robots' logs are re-decoded in parallel, one process per
    robot up to ``workers`` (default: the CPU count; 1 decodes in this process):
    decoding the raw bytes and re-running a fresh engine is most of the cost, and each
    robot's is independent. The engines' exports are plain GTSAM factors and values,
    which pickle."""
    dirs = [run_dir / robot for robot in robots]
    saved = {d: None if from_logs else saved_input(d) for d in dirs}
    todo = [d for d in dirs if saved[d] is None]
    workers = min(len(todo), workers or os.cpu_count() or 1)
    if workers > 1:
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
            decoded = dict(zip(todo, pool.map(robot_input, todo), strict=True))
    else:
        decoded = {d: robot_input(d) for d in todo}
    found = {d: item for d, item in saved.items() if item is not None} | decoded
    results = [found[d] for d in dirs]
    inputs, dts, qs = [], set(), set()
    for item, dt, q in results:
        inputs.append(item)
        dts.add(dt)
        qs.add(q)
    if len(dts) != 1 or len(qs) != 1:
        raise ValueError(f"robots track on different grids or models: dt {dts}, q {qs}")
    model = TargetModel(dt=dts.pop(), q=qs.pop())
    solution = CentralizedReference(inputs, model).solve(covariances=False)
    return {
        tid: (solution.target_times[tid], solution.target_means[tid])
        for tid in solution.target_means
    }
