"""Cost of the LIO-SAM adapter's own work (bridge/ros1): no roscore needed.

- shadow graph: time to add one keyframe (ISAM2 QR update + marginal of the new key, as
  LIO-SAM's gate needs) and to answer ``pose_marginal`` over 10 stamps, at several
  graph sizes;
- cloud conversion: ``cloud_from_scan`` of a full VLP-16 revolution (28 800 points) into
  a genpy PointCloud2 and its ROS 1 serialisation.

Writes benchmarks/results/bridge_lio_sam.json and .md with the machine description.
Run: ``.venv/bin/python benchmarks/bridge_lio_sam.py [--repeats R]`` (median of R).
"""

from __future__ import annotations

import argparse
import io
import json
import math
import statistics
import time
from pathlib import Path

import _paths  # noqa: F401  (before any project import: see _paths.py)
import numpy as np

from bridge.ros1.lio_sam_marginal import interpolated_factor
from bridge.ros1.lio_sam_shadow import LioSamShadowGraph, pose3
from bridge.ros1.ros1_path import enable_ros1
from estimation.types import LIDAR_POINT_DTYPE, LidarScan, PoseEstimate
from field.machine import machine

RESULTS = Path(__file__).parent / "results"


def shadow_costs(size: int) -> dict[str, float]:
    shadow = LioSamShadowGraph()
    q = np.array([0.0, 0.0, math.sin(0.15), math.cos(0.15)])
    heading = np.array([math.cos(0.3), math.sin(0.3), 0.0])
    keyframes = []
    add_times = []
    for k in range(size):
        position = heading * k + [1.0, 1.0, 0.0]
        t0 = time.perf_counter()
        shadow.add_keyframe(float(k), pose3(position, q))
        add_times.append(time.perf_counter() - t0)
        keyframes.append(PoseEstimate(float(k), position, q))
    stamps = list(np.linspace(size - 10.5, size - 1.2, 10))
    t0 = time.perf_counter()
    interpolated_factor(shadow, keyframes, stamps, 1.0)
    marginal = time.perf_counter() - t0
    return {"add_keyframe_ms_last10": 1e3 * statistics.mean(add_times[-10:]),
            "pose_marginal_10_stamps_ms": 1e3 * marginal}  # fmt: skip


def cloud_cost() -> float:
    enable_ros1()
    from bridge.ros1.messages import cloud_from_scan

    rng = np.random.default_rng(0)
    points = np.zeros(28_800, dtype=LIDAR_POINT_DTYPE)
    for name in ("x", "y", "z", "intensity"):
        points[name] = rng.normal(size=points.size)
    points["ring"] = rng.integers(0, 16, points.size)
    scan = LidarScan(0.0, points)
    t0 = time.perf_counter()
    msg, _ = cloud_from_scan(scan, "velodyne")
    buffer = io.BytesIO()
    msg.serialize(buffer)
    return 1e3 * (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    rows = []
    for size in (50, 200, 500):
        runs = [shadow_costs(size) for _ in range(args.repeats)]
        rows.append({"keyframes": size, **{k: statistics.median(r[k] for r in runs)
                                           for k in runs[0]}})  # fmt: skip
    cloud_ms = statistics.median(cloud_cost() for _ in range(args.repeats))
    result = {"machine": machine(), "shadow_graph": rows, "vlp16_cloud_to_pointcloud2_ms": cloud_ms}
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "bridge_lio_sam.json").write_text(json.dumps(result, indent=2))
    lines = ["# LIO-SAM adapter costs (bridge/ros1)", "", f"Machine: {result['machine']}", "",
             "| keyframes | add keyframe (ms, mean of last 10) | pose_marginal, 10 stamps (ms) |",
             "|---|---|---|"]  # fmt: skip
    for r in rows:
        lines.append(f"| {r['keyframes']} | {r['add_keyframe_ms_last10']:.2f} | "
                     f"{r['pose_marginal_10_stamps_ms']:.2f} |")  # fmt: skip
    lines += [
        "",
        f"VLP-16 revolution (28 800 points) to PointCloud2 + serialise: {cloud_ms:.2f} ms",
    ]
    (RESULTS / "bridge_lio_sam.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
