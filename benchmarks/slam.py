"""SLAM engine benchmark: per-ingest time, CPU seconds per simulated second, ATE, marginals.

Full sensor rates (IMU 200 Hz, CAN wheel odometry 50 Hz, GPS 10 Hz) from the seeded
synthetic stream of tests/slam/synthetic.py. One row per engine: add an entry to
``ENGINES`` (a name and a function that builds an engine for a run) to benchmark
another engine on the same stream.

Writes benchmarks/results/slam.json and .md with the machine description.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "slam"))  # the synthetic stream generator

from lio_runs import lidar_engine, make_lidar_run  # noqa: E402
from synthetic import DATUM, SyntheticRun, make_run  # noqa: E402

from estimation.slam.base import SlamEngine  # noqa: E402
from estimation.slam.wheel_gps import WheelGpsConfig, WheelGpsEngine  # noqa: E402


def machine() -> dict[str, object]:
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "platform": platform.platform(), "load_avg_1m": os.getloadavg()[0]}


def _wheel_gps(run: SyntheticRun) -> SlamEngine:
    return WheelGpsEngine(WheelGpsConfig(datum=DATUM, initial_pose=run.initial_pose))


ENGINES: dict[str, Callable[[SyntheticRun], SlamEngine]] = {
    "wheel_gps": _wheel_gps,
    "lidar_inertial": lidar_engine,  # type: ignore[dict-item]
}
#: Engines that need another stream (lidar) and its longest sensible run (the room).
RUNS: dict[str, Callable[..., SyntheticRun]] = {"lidar_inertial": make_lidar_run}  # type: ignore[dict-item]
MAX_SIM_S: dict[str, float] = {"lidar_inertial": 12.0}


def _percentile(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def bench(name: str, factory: Callable[[SyntheticRun], SlamEngine], duration: float,
          seed: int) -> dict[str, object]:
    duration = min(duration, MAX_SIM_S.get(name, duration))
    run = RUNS.get(name, make_run)(seed, duration=duration)
    engine = factory(run)
    per_type: dict[str, list[float]] = {}
    cpu0 = time.process_time()
    wall0 = time.perf_counter()
    for m in run.measurements:
        t = time.perf_counter()
        engine.ingest(m)
        per_type.setdefault(type(m).__name__, []).append(time.perf_counter() - t)
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    traj = engine.trajectory()
    err = [np.linalg.norm(p.position[:2] - run.truth_at(p.stamp)[:2]) for p in traj]
    rng = np.random.default_rng(seed)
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
        kind: {"count": len(v), "mean_us": 1e6 * statistics.fmean(v),
               "p95_us": 1e6 * _percentile(v, 95), "max_ms": 1e3 * max(v)}
        for kind, v in per_type.items()
    }
    health = engine.health()
    return {
        "engine": name, "sim_seconds": duration, "wall_s": wall,
        "cpu_s_per_sim_s": cpu / duration, "ate_rms_m": float(np.sqrt(np.mean(np.square(err)))),
        "ate_max_m": float(np.max(err)), "nodes": health.get("nodes"),
        "factors": health.get("factors"), "ingest": ingest, "marginal_query": queries,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--duration", type=float, default=60.0, help="simulated seconds")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = parser.parse_args()
    rows = [bench(name, f, args.duration, args.seed) for name, f in ENGINES.items()]
    report = {"benchmark": "slam", "rates_hz": {"imu": 200, "odometry": 50, "gps": 10},
              "rows": rows, "machine": machine()}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "slam.json").write_text(json.dumps(report, indent=2))
    m = report["machine"]
    lines = [
        "# SLAM engines", "",
        f"Synthetic run of {args.duration:.0f} s at IMU 200 Hz, odometry 50 Hz, GPS 10 Hz "
        f"(seed {args.seed}). Machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, "
        f"1-min load {m['load_avg_1m']:.2f} (shared machine; single run).", "",
        "| engine | CPU s / sim s | ATE RMS (m) | ATE max (m) | nodes | ingest mean µs "
        "(imu / odo / gps) | gps p95 µs | scan mean / p95 ms | marginal 1 / 2 / 5 stamps (ms) "
        "| newest (ms) | sim s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ing, q = r["ingest"], r["marginal_query"]

        def mean(kind: str, ing: dict = ing) -> str:
            return f"{ing[kind]['mean_us']:.0f}" if kind in ing else "-"

        gps_p95 = f"{ing['GpsFix']['p95_us']:.0f}" if "GpsFix" in ing else "-"
        scan = ing.get("LidarScan")
        scan_ms = f"{scan['mean_us'] / 1e3:.1f} / {scan['p95_us'] / 1e3:.1f}" if scan else "-"
        lines.append(
            f"| {r['engine']} | {r['cpu_s_per_sim_s']:.3f} | {r['ate_rms_m']:.3f} | "
            f"{r['ate_max_m']:.3f} | {r['nodes']} | {mean('ImuSample')} / "
            f"{mean('WheelOdometry')} / {mean('GpsFix')} | {gps_p95} | {scan_ms} | "
            f"{q['1_stamps_median_ms']:.2f} / {q['2_stamps_median_ms']:.2f} / "
            f"{q['5_stamps_median_ms']:.2f} | {q['newest_ms']:.2f} | {r['sim_seconds']:.0f} |"
        )
    (args.out / "slam.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
