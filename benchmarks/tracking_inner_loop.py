"""Cost and exactness of one robot's inner loop (paper steps 3-8) in the linear testbed.

For each engine (landmark smoother, GPS fixed-lag filter) and run length, feeds a
seeded testbed world through ``run_inner_loop`` and reports: detections processed,
pose stamps held by tracking (exact mode), the loop's wall time (SLAM ingest +
tracking steps 3-8, median of R runs) and that time per detection, the largest
difference of the final
target and pose estimates (means and covariances) from the single-graph reference,
relative to max(1, largest entry): an unobserved target's covariance grows to ~1e4 m².
Writes benchmarks/results/tracking_inner_loop.{json,md} with the machine description.

Usage: .venv/bin/python benchmarks/tracking_inner_loop.py [--durations 10 20 40] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import _paths  # noqa: F401  (before any project import: see _paths.py)
import numpy as np

from estimation.slam.base import SlamEngine
from estimation.slam.linear import GpsLagFilter, LandmarkSmoother
from estimation.testbed.pipeline import run_inner_loop
from estimation.testbed.single_graph import reference_pose_name, single_graph
from estimation.testbed.world import LinearWorld, RobotSpec, TargetSpec, WorldConfig
from estimation.tracking import TrackingModule
from estimation.types import TargetDetection
from field.machine import machine

RESULTS = Path(__file__).parent / "results"
PRIOR = (np.zeros(4), 25.0 * np.eye(4))


def one_run(engine: str, duration: float) -> dict[str, float]:
    world = LinearWorld(
        WorldConfig(seed=1, duration=duration, target_q=1e-5),
        [RobotSpec("r1", radius=6.0, angular_speed=0.15)],
        [TargetSpec("T1", (2.0, 0.0, 1.0, -0.4), (0.2, 0.2), 0.5)],
    )
    slam: SlamEngine = (
        LandmarkSmoother(world.prior("r1"))
        if engine == "landmark_smoother"
        else GpsLagFilter(world.prior("r1"), lag=duration + 1.0)
    )
    tracking = TrackingModule("r1", slam, model=world.model)
    tracking.add_target("T1", *PRIOR)
    t0 = time.perf_counter()
    fed = run_inner_loop(world.stream("r1"), slam, tracking)
    elapsed = time.perf_counter() - t0
    tracking.advance_to(duration)
    tracking.exchange()
    ref = single_graph(
        "r1",
        world.prior("r1"),
        fed,
        {"T1": PRIOR},
        end_stamp=duration,
        model=world.model,
        use_landmarks=engine == "landmark_smoother",
        use_gps=engine != "landmark_smoother",
    )
    mt, Pt = tracking.target_estimate("T1")
    mr, Pr = ref.moments(["T1"])
    stamps = list(tracking.pose_stamps)
    pf = slam.pose_marginal(stamps)
    mq, Pq = ref.moments([reference_pose_name("r1", s) for s in stamps])

    def rel(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.abs(a - b).max() / max(1.0, np.abs(b).max()))

    err = max(
        rel(mt, mr),
        rel(Pt, Pr),
        rel(np.linalg.solve(pf.information, pf.information_vector), mq),
        rel(np.linalg.inv(pf.information), Pq),
    )
    n_det = sum(isinstance(m, TargetDetection) for m in fed)
    return {
        "detections": n_det,
        "pose_stamps": len(stamps),
        "loop_s": elapsed,
        "max_rel_error": float(err),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--durations", type=float, nargs="+", default=[10.0, 20.0, 40.0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    rows = []
    for engine in ("landmark_smoother", "gps_lag_filter"):
        for duration in args.durations:
            runs = [one_run(engine, duration) for _ in range(args.repeats)]
            loop = statistics.median(r["loop_s"] for r in runs)
            rows.append(
                {
                    "engine": engine,
                    "duration_s": duration,
                    "detections": runs[0]["detections"],
                    "pose_stamps": runs[0]["pose_stamps"],
                    "loop_s_median": loop,
                    "ms_per_detection": 1e3 * loop / max(1, runs[0]["detections"]),
                    "max_rel_error_vs_single_graph": max(r["max_rel_error"] for r in runs),
                }
            )
    RESULTS.mkdir(exist_ok=True)
    out = {"benchmark": "tracking_inner_loop", "machine": machine(), "rows": rows}
    (RESULTS / "tracking_inner_loop.json").write_text(json.dumps(out, indent=2) + "\n")
    lines = [
        "# Tracking inner loop (linear testbed, exact mode)",
        "",
        f"Machine: {out['machine']}",
        "",
        "| engine | run (s) | detections | pose stamps | loop (s) | ms/detection | max rel. err |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['engine']} | {r['duration_s']:.0f} | {r['detections']} | {r['pose_stamps']} "
            f"| {r['loop_s_median']:.3f} | {r['ms_per_detection']:.2f} "
            f"| {r['max_rel_error_vs_single_graph']:.1e} |"
        )
    (RESULTS / "tracking_inner_loop.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
