"""The estimator's own compute per detection, without any contention (issue 5 latency).

A detection's latency in a live node (benchmarks/field.py) is its queueing behind
other events, the wait for SLAM's horizon, and the work of processing it, all on a
2-core machine shared by two robots and the emulated hardware. This script isolates
the last part: it runs ``field sim`` (default fleet, 1x), then re-runs each robot's
estimator from its log with ``field replay`` in this one process, single-threaded,
with nothing else running, and times the stages a detection goes through (wall time
around the methods below, ``time.perf_counter``). That is the floor of the in-node
latency that scheduling can only add to.

Stages (methods wrapped during the replay only; the estimates are unchanged, replay
checks them against the recorded ones):

- ``on_detections``: a stamp's batch of detections in tracking (steps 3-5) — contains
  the next three rows when they happen;
- ``pose_marginal``: SLAM's joint marginal over the detections' poses (a pose node at
  the stamp, one iSAM2 update, the marginal);
- ``isam_commit``: every ``IsamGraph.commit`` (one ``ISAM2.update``), wherever called;
- ``advance_to``: the target (and link CF) prediction to the stamp (live, the idle
  node usually has it precomputed: ``RobotEstimator.prepare``; replay never does);
- ``send_pose_information``: steps 7-8 (the next SLAM event pays it, not the detection);
- ``open_round``: a fusion round's prediction and messages.

``.venv/bin/python benchmarks/field_compute.py [--run-dir DIR]`` writes
benchmarks/results/field_compute.{json,md}; with ``--run-dir`` it replays an existing
``field sim`` run directory instead of making one.
"""

from __future__ import annotations

import argparse
import functools
import json
import shutil
import subprocess
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import _paths  # noqa: F401  (before any project import: see _paths.py)
import numpy as np
from _results import publish

from estimation.slam import gtsam_support, lidar_inertial, wheel_gps
from estimation.tracking import TrackingModule
from field.config import load_robot_config
from field.estimator import RobotEstimator
from field.machine import machine
from field.replay import replay

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = ("husky1", "husky2")
STAGES: tuple[tuple[type, str, str], ...] = (
    (TrackingModule, "on_detections", "on_detections"),
    (lidar_inertial.LidarInertialEngine, "pose_marginal", "pose_marginal"),
    (wheel_gps.WheelGpsEngine, "pose_marginal", "pose_marginal"),
    (gtsam_support.IsamGraph, "commit", "isam_commit"),
    (TrackingModule, "advance_to", "advance_to"),
    (TrackingModule, "send_pose_information", "send_pose_information"),
    (RobotEstimator, "open_round", "open_round"),
)


def _timed(method: Callable[..., Any], samples: list[float]) -> Callable[..., Any]:
    @functools.wraps(method)
    def timed(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        try:
            return method(*args, **kwargs)
        finally:
            samples.append(time.perf_counter() - start)

    return timed


def replay_timed(robot_dir: Path) -> dict[str, dict[str, float]]:
    """Replay one robot's log with the stages timed; percentiles in ms per stage."""
    samples: defaultdict[str, list[float]] = defaultdict(list)
    originals = [(cls, name, getattr(cls, name)) for cls, name, _ in STAGES]
    try:
        for cls, name, label in STAGES:
            setattr(cls, name, _timed(getattr(cls, name), samples[label]))
        result = replay(robot_dir)
    finally:
        for cls, name, method in originals:
            setattr(cls, name, method)
    if result.max_difference() != 0.0 or result.diverged:
        raise RuntimeError(
            f"{robot_dir}: replay did not reproduce the live estimates (max difference "
            f"{result.max_difference():.3g}, diverged at events {result.diverged[:5]})"
        )
    out: dict[str, dict[str, float]] = {
        "replay": {"events": float(result.events), "max_difference": result.max_difference()}
    }
    for label, values in samples.items():
        if values:
            ms = 1000.0 * np.asarray(values)
            half = ms.size // 2
            out[label] = {
                "n": float(ms.size),
                "mean_ms": float(ms.mean()),
                "mean_first_half_ms": float(ms[:half].mean()) if half else float("nan"),
                "mean_second_half_ms": float(ms[half:].mean()),
                "p50_ms": float(np.percentile(ms, 50)),
                "p99_ms": float(np.percentile(ms, 99)),
                "max_ms": float(ms.max()),
            }
    return out


def fresh_run(run_dir: Path, duration: float) -> None:
    shutil.rmtree(run_dir, ignore_errors=True)
    cmd = [sys.executable, "-m", "field.cli", "sim", "--speed", "1", "--duration",
           str(duration), "--run-dir", str(run_dir), "--no-reference"]  # fmt: skip
    done = subprocess.run(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=900
    )
    if done.returncode != 0:
        raise RuntimeError(f"field sim failed ({done.returncode}):\n{done.stdout[-3000:]}")


def markdown(report: dict[str, Any]) -> str:
    m = report["machine"]
    lines = [
        "# Estimator compute per detection, replayed without contention",
        "",
        f"Machine: {m['cpu']}, {m['cores']} cores (shared), Python {m['python']}; 1-min "
        f"load at start {m['load_avg_1m']:.2f} (the replays run alone only if nothing else "
        f"does). Log: {report['source']}, {report['duration']:g} s of sim time; each robot "
        "replayed alone, single-threaded (`field replay`; the script stops unless the "
        "replayed estimates equal the logged ones exactly).",
        "",
        "| robot | engine | stage | calls | mean (ms) | mean, 1st / 2nd half of the run (ms) "
        "| p50 (ms) | p99 (ms) | max (ms) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for robot, row in report["robots"].items():
        for label in dict.fromkeys(label for _, _, label in STAGES):
            s = row["stages"].get(label)
            if s is None:
                continue
            lines.append(
                f"| {robot} | {row['engine']} | {label} | {s['n']:.0f} | {s['mean_ms']:.2f} "
                f"| {s['mean_first_half_ms']:.2f} / {s['mean_second_half_ms']:.2f} "
                f"| {s['p50_ms']:.2f} | {s['p99_ms']:.2f} | {s['max_ms']:.2f} |"
            )
    lines += [
        "",
        "Stages: see the docstring of benchmarks/field_compute.py. The two halves show "
        "whether a stage's cost grows with the run (SLAM slides: `slam.params.window_s`).",
        "",
    ]
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--run-dir", help="replay this field sim run instead of a new one")
    parser.add_argument("--duration", type=float, default=60.0)
    args = parser.parse_args()
    report: dict[str, Any] = {"machine": machine(), "duration": args.duration, "robots": {}}
    run_dir = Path(args.run_dir) if args.run_dir else Path("/tmp/field-compute")
    report["source"] = "`field sim` of the default fleet at 1x"
    if not args.run_dir:
        fresh_run(run_dir, args.duration)
    else:
        report["duration"] = float(json.loads((run_dir / "summary.json").read_text())["sim_s"])
        report["source"] = f"the run directory {run_dir}"
    for robot in ROBOTS:
        engine = load_robot_config(run_dir / robot / "config.yaml").slam.engine
        stages = replay_timed(run_dir / robot)
        report["robots"][robot] = {"engine": engine.value, "stages": stages}
        print(f"{robot}: replayed", flush=True)
    publish("field_compute", report, markdown(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
