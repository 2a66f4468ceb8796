"""SLAM engine benchmark on emulated data: per-scan time, CPU s per sim s, ATE, marginals.

The streams come from tests/slam/emulated.py: the default scenario's hall with the
sim_hw device emulators decoded by the real drivers, at full rate (VLP-16 10 Hz at
0.2 deg, IMU 200 Hz HIGHRES_IMU, GPS 10 Hz, CAN wheel odometry 50 Hz). husky1 has the
lidar; the lidar-inertial engine runs on it, the wheel-GPS engine on husky2 (and on
husky1 for a like-for-like row). Emulation is not timed; engine CPU is
``time.process_time`` around the engine's ``ingest`` calls only. The last row times
the centralized nonlinear reference (estimation/slam/reference.py) on the same run.

Writes benchmarks/results/slam.json and .md with the machine description.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import _paths  # noqa: F401  (before any project import: see _paths.py)
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
# benchmarks/drivers.py would shadow the drivers package: import from the repository root.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != ROOT / "benchmarks"]
sys.path[:0] = [str(ROOT), str(ROOT / "tests" / "slam")]  # the emulated-run builder

from emulated import EmulatedRun, emulate, lio_config, perturbed_start  # noqa: E402

from estimation.slam.base import SlamEngine  # noqa: E402
from estimation.slam.lidar_inertial import LidarInertialEngine  # noqa: E402
from estimation.slam.reference import CentralizedReference, RobotInput, TargetModel  # noqa: E402
from estimation.slam.wheel_gps import WheelGpsConfig, WheelGpsEngine  # noqa: E402
from field.machine import machine  # noqa: E402


def _wheel_gps(run: EmulatedRun, rid: str) -> SlamEngine:
    start = perturbed_start(run.robots[rid], run.seed, 0.1, 0.05)
    return WheelGpsEngine(WheelGpsConfig(datum=run.datum, initial_pose=start))


def _lidar_inertial(run: EmulatedRun, rid: str) -> SlamEngine:
    return LidarInertialEngine(lio_config(run, rid))


#: (row name, robot, factory): each engine ingests that robot's emulated streams.
ENGINES: list[tuple[str, str, Callable[[EmulatedRun, str], SlamEngine]]] = [
    ("lidar_inertial", "husky1", _lidar_inertial),
    ("wheel_gps", "husky2", _wheel_gps),
    ("wheel_gps", "husky1", _wheel_gps),
]


def _percentile(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def bench(
    name: str, rid: str, factory: Callable[[EmulatedRun, str], SlamEngine], run: EmulatedRun
) -> tuple[dict[str, object], SlamEngine]:
    duration = run.duration
    streams = run.robots[rid]
    engine = factory(run, rid)
    per_type: dict[str, list[float]] = {}
    cpu0 = time.process_time()
    wall0 = time.perf_counter()
    for m in streams.measurements:
        t = time.perf_counter()
        engine.ingest(m)
        per_type.setdefault(type(m).__name__, []).append(time.perf_counter() - t)
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    traj = engine.trajectory()
    err = [np.linalg.norm(p.position[:2] - streams.truth_at(p.stamp)[:2]) for p in traj]
    rng = np.random.default_rng(run.seed)
    queries: dict[str, float] = {}
    for n in (1, 2, 5):
        times = []
        for _ in range(10):
            stamps = sorted(rng.uniform(1.0, duration - 0.1, n))
            t = time.perf_counter()
            engine.pose_marginal(list(stamps))
            times.append(time.perf_counter() - t)
        queries[f"{n}_stamps_median_ms"] = 1e3 * statistics.median(times)
    t = time.perf_counter()
    engine.pose_marginal([duration - 0.02])
    queries["newest_ms"] = 1e3 * (time.perf_counter() - t)
    ingest = {
        kind: {
            "count": len(v),
            "mean_us": 1e6 * statistics.fmean(v),
            "p95_us": 1e6 * _percentile(v, 95),
            "max_ms": 1e3 * max(v),
        }
        for kind, v in per_type.items()
    }
    health = engine.health()
    row = {
        "engine": name,
        "robot": rid,
        "sim_seconds": duration,
        "wall_s": wall,
        "cpu_s_per_sim_s": cpu / duration,
        "ate_rms_m": float(np.sqrt(np.mean(np.square(err)))),
        "ate_max_m": float(np.max(err)),
        "nodes": health.get("nodes"),
        "factors": health.get("factors"),
        "keyframes": health.get("keyframes"),
        "scans_skipped": health.get("scans_skipped"),
        "ingest": ingest,
        "marginal_query": queries,
    }
    return row, engine


def bench_reference(run: EmulatedRun, engines: dict[str, SlamEngine]) -> dict[str, object]:
    """Export both robots' graphs at their detection stamps and solve the batch problem."""
    cpu0 = time.process_time()
    inputs = []
    for rid, engine in engines.items():
        dets = [d for d in run.robots[rid].detections if 0.5 <= d.stamp <= run.duration - 0.1]
        export = engine.export_graph(sorted({d.stamp for d in dets}))  # type: ignore[attr-defined]
        inputs.append(RobotInput(rid, export, dets))
    reference = CentralizedReference(inputs, TargetModel(dt=run.target_dt, q=1e-4))
    solution = reference.solve()
    cpu = time.process_time() - cpu0
    sq = []
    for tid, means in solution.target_means.items():
        k = np.round(solution.target_times[tid] / run.target_dt).astype(int)
        sq += list(np.sum(((means - run.targets[tid][k])[:, [0, 2]]) ** 2, axis=1))
    return {
        "cpu_s": cpu,
        "factors": int(reference.graph.size()),
        "targets": len(solution.target_means),
        "target_rmse_m": float(np.sqrt(np.mean(sq))),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--duration", type=float, default=20.0, help="simulated seconds")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = parser.parse_args()
    cpu0 = time.process_time()
    run = emulate(args.seed, args.duration, ("husky1", "husky2"), ("husky1",))
    emulation_cpu = time.process_time() - cpu0
    rows, by_robot = [], {}
    for name, rid, factory in ENGINES:
        row, engine = bench(name, rid, factory, run)
        rows.append(row)
        by_robot.setdefault(rid, engine)  # lidar-inertial on husky1, wheel-GPS on husky2
    reference = bench_reference(run, by_robot)
    report = {
        "benchmark": "slam",
        "data": "sim_hw emulated (tests/slam/emulated.py)",
        "rates_hz": {"lidar": 10, "imu": 200, "odometry_can": 50, "gps": 10},
        "emulation_cpu_s": emulation_cpu,
        "rows": rows,
        "reference": reference,
        "machine": machine(),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "slam.json").write_text(json.dumps(report, indent=2))
    m = report["machine"]
    lines = [
        "# SLAM engines on emulated data",
        "",
        f"sim_hw emulated run of {args.duration:.0f} s (seed {args.seed}, default scenario "
        "hall): VLP-16 10 Hz at 0.2 deg (~27k points/scan), IMU 200 Hz and GPS 10 Hz over "
        "MAVLink/UDP, CAN wheel odometry 50 Hz, all decoded by the real drivers. Engine CPU "
        f"only (emulation took {emulation_cpu:.1f} CPU s, not counted). Machine: {m['cpu']}, "
        f"{m['cores']} cores, Python {m['python']}, 1-min load {m['load_avg_1m']:.2f} "
        "(shared machine; single run).",
        "",
        "| engine | robot | CPU s / sim s | ATE RMS (m) | ATE max (m) | nodes | ingest mean µs "
        "(imu / odo / gps) | gps p95 µs | scan mean / p95 ms | marginal 1 / 2 / 5 stamps (ms) "
        "| newest (ms) | keyframes / scans |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ing, q = r["ingest"], r["marginal_query"]

        def mean(kind: str, ing: dict = ing) -> str:
            return f"{ing[kind]['mean_us']:.0f}" if kind in ing else "-"

        gps_p95 = f"{ing['GpsFix']['p95_us']:.0f}" if "GpsFix" in ing else "-"
        scan = ing.get("LidarScan")
        lidar = bool(scan) and r["engine"] == "lidar_inertial"
        scan_ms = f"{scan['mean_us'] / 1e3:.1f} / {scan['p95_us'] / 1e3:.1f}" if lidar else "-"
        registered = f"{r['keyframes']} / {scan['count']}" if lidar else "-"
        lines.append(
            f"| {r['engine']} | {r['robot']} | {r['cpu_s_per_sim_s']:.3f} | {r['ate_rms_m']:.3f} | "
            f"{r['ate_max_m']:.3f} | {r['nodes']} | {mean('ImuSample')} / "
            f"{mean('WheelOdometry')} / {mean('GpsFix')} | {gps_p95} | {scan_ms} | "
            f"{q['1_stamps_median_ms']:.2f} / {q['2_stamps_median_ms']:.2f} / "
            f"{q['5_stamps_median_ms']:.2f} | {q['newest_ms']:.2f} | {registered} |"
        )
    lines += [
        "",
        "Only keyframe scans are deskewed and registered (estimation/slam/lidar_scans.py: "
        "decided on the IMU prediction); the other scans cost the prediction only.",
        "",
        f"Centralized reference (both robots, {reference['targets']} targets, "
        f"{reference['factors']} factors): {reference['cpu_s']:.2f} CPU s for export + LM + "
        f"marginals; target RMSE {reference['target_rmse_m']:.3f} m.",
    ]
    (args.out / "slam.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
