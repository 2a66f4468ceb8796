"""The centralized reference of a fleet run, rebuilt from the robots' run logs.

Each robot's raw device bytes are re-decoded by its drivers (``field.replay``) and fed,
in the recorded order, to a *fresh* SLAM engine of the configured kind that never
receives the tracking module's pose factors (those carry fused target information
and would count it twice); its detections are collected. One batch problem over all
robots' SLAM factors and all detections (``estimation.slam.reference``) then gives the
centralized target estimates on the tracking grid: the yardstick each robot's
decentralized estimates are scored against (``rmse_vs_centralized`` in the summary).
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from estimation.slam.reference import CentralizedReference, RobotInput, TargetModel
from estimation.types import TargetDetection
from field.config import load_robot_config
from field.devices import replay_device
from field.engines import make_slam_engine
from field.journal import MEASUREMENT
from field.replay import Measurements, device_of, recording


def robot_input(run_dir: Path) -> tuple[RobotInput, float, float]:
    """One robot's SLAM factors (fresh engine) and detections; (input, dt, q)."""
    config = load_robot_config(run_dir / "config.yaml")
    log = run_dir / "run.mcap"
    engine = make_slam_engine(config.slam, full_history=True)  # every detection's pose
    recorded = recording(log, config.id)
    devices = {
        kind: Measurements(replay_device(kind, frames, config.id))
        for kind, frames in recorded.frames.items()
    }
    detections: list[TargetDetection] = []
    for entry in recorded.journal:
        if entry.kind != MEASUREMENT:
            continue
        value = device_of(devices, entry.source, log).get(int(entry.index))
        if isinstance(value, TargetDetection):
            detections.append(value)
        else:
            engine.ingest(value)
    stamps = [s.stamp for s in engine.trajectory()]
    first, last = (min(stamps), max(stamps)) if stamps else (0.0, -1.0)
    usable = [d for d in detections if first <= d.stamp <= last]  # where SLAM has data
    export = engine.export_graph(sorted({d.stamp for d in usable}))  # type: ignore[attr-defined]
    tracking = config.tracking
    return RobotInput(config.id, export, usable), tracking.dt_s, tracking.process_noise


def solve(
    run_dir: Path, robots: list[str], workers: int | None = None
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Centralized target means on the grid: id -> (times, means [K, 4]).

    The robots' logs are re-decoded in parallel, one process per robot up to
    ``workers`` (default: the CPU count; 1 decodes in this process): decoding the
    raw bytes and re-running a fresh engine is most of the cost, and each robot's is
    independent. The engines' exports are plain GTSAM factors and values, which
    pickle."""
    dirs = [run_dir / robot for robot in robots]
    workers = min(len(dirs), workers or os.cpu_count() or 1)
    if workers > 1:
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
            results = list(pool.map(robot_input, dirs))
    else:
        results = [robot_input(d) for d in dirs]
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
