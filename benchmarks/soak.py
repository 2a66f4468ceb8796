"""Soak benchmark: memory and CPU of each robot node over a long emulated run (issue 5).

Runs ``field sim`` on the default fleet for ``--duration`` sim seconds (default 600 at
the default 1.5x), once per variant (``VARIANTS``: as configured, and with the SLAM
engines' sliding window off), and samples, every ``--every`` wall seconds, each robot's node
process (``/proc/<pid>/status`` VmRSS; utime + stime of ``/proc/<pid>/stat``) and the
node's child processes (the lidar-inertial robot's SLAM job worker) apart. Reported
per process: RSS at the first and last sample, the growth rate (least-squares slope of
RSS over the samples after the first third of the run: start-up allocations and the
caches filling are left out) in MB per wall minute and per hour, CPU in cores over
the run; from the run log, the node's in-node detection latency (``field.latency``:
queue + hold, p50 / p99) over its last window.

``.venv/bin/python benchmarks/soak.py [--duration 600] [--quick]`` writes
benchmarks/results/soak.{json,md}.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import _paths  # noqa: F401  (before any project import: see _paths.py)
import numpy as np
from _fleet import fleet_copy
from _procs import children, cpu_s, role
from _results import publish

from field.latency import read_latency
from field.machine import machine

ROOT = Path(__file__).resolve().parents[1]


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def sample(parent: int) -> dict[str, tuple[float, float]]:
    """(RSS MB, CPU s) of each robot node (``<robot>``) and its children (``<robot>/worker``)."""
    out: dict[str, tuple[float, float]] = {}
    for pid in children(parent):
        robot = role(pid)
        if robot is None or robot == "sim_hw":
            continue
        for name, p in [(robot, pid)] + [(f"{robot}/worker", c) for c in children(pid)]:
            rss, cpu = rss_mb(p), cpu_s(p)
            if rss is not None and cpu is not None:
                out[name] = (rss, cpu)
    return out


def growth(series: list[tuple[float, float, float]]) -> dict[str, float]:
    """First/last RSS, slope after the first third (MB/min), CPU cores over the run."""
    t = np.array([s[0] for s in series])
    rss = np.array([s[1] for s in series])
    late = t >= t[0] + (t[-1] - t[0]) / 3
    slope = float(np.polyfit(t[late], rss[late], 1)[0]) * 60 if late.sum() >= 3 else float("nan")
    cores = (series[-1][2] - series[0][2]) / (t[-1] - t[0]) if t[-1] > t[0] else float("nan")
    return {
        "rss_first_mb": float(rss[0]),
        "rss_last_mb": float(rss[-1]),
        "rss_max_mb": float(rss.max()),
        "growth_mb_per_min": slope,
        "growth_mb_per_hour": 60 * slope,
        "cpu_cores": float(cores),
        "samples": len(series),
    }


#: variant -> what it changes in every robot's config sections (benchmarks/_fleet.py)
VARIANTS: dict[str, dict[str, dict[str, Any]]] = {
    "default": {},
    "no SLAM window": {"slam": {"params": {"window_s": None}}},
}


def run(variant: str, duration: float, speed: float, every: float, tmp: Path) -> dict[str, Any]:
    run_dir = tmp / "run"
    fleet = fleet_copy(tmp / "fleet.yaml", robot_sections=VARIANTS[variant])
    cmd = [sys.executable, "-m", "field.cli", "sim", str(fleet), "--speed", f"{speed:g}",
           "--duration", f"{duration:g}", "--run-dir", str(run_dir), "--no-reference"]  # fmt: skip
    series: dict[str, list[tuple[float, float, float]]] = {}
    start = time.monotonic()
    with subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL) as proc:
        while proc.poll() is None:
            now = time.monotonic() - start
            for name, (rss, cpu) in sample(proc.pid).items():
                series.setdefault(name, []).append((now, rss, cpu))
            time.sleep(every)
    if proc.returncode != 0:
        raise SystemExit(f"field sim exited with {proc.returncode}; see {run_dir}")
    result: dict[str, Any] = {
        "variant": variant, "duration_sim_s": duration, "speed": speed, "processes": {},
    }  # fmt: skip
    for name, rows in sorted(series.items()):
        result["processes"][name] = growth(rows)
    for robot in [n for n in series if "/" not in n]:
        log = run_dir / robot / "run.mcap"
        lat = read_latency(log, robot)
        result["processes"][robot]["latency_total_ms"] = lat.get("total", {})
    return result


def markdown(report: dict[str, Any]) -> str:
    m, first = report["machine"], report["runs"][0]
    lines = [
        "# Soak: memory and CPU of the robot nodes over a long emulated run",
        "",
        f"Machine: {m['cpu']}, {m['cores']} cores (shared), Python {m['python']}, "
        f"{m['platform']}; 1-min load at start {m['load_avg_1m']:.2f}. `field sim` on "
        f"the default fleet, {first['duration_sim_s']:g} sim s at {first['speed']:g}x, "
        "the variants one after the other; growth: least-squares slope of RSS after the "
        "first third of the run; latency: detection queued to its estimate published "
        "(`field.latency` `total`, the node's last window of 2048 detections).",
        "",
        "| variant | process | RSS first / last / max (MB) | growth (MB/min wall) "
        "| growth (MB/h) | CPU (cores) | in-node latency p50 / p99 (ms) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in report["runs"]:
        for name, p in r["processes"].items():
            lat = p.get("latency_total_ms", {})
            latency = f"{lat['p50_ms']:.1f} / {lat['p99_ms']:.1f}" if "p99_ms" in lat else "-"
            lines.append(
                f"| {r['variant']} | {name} | {p['rss_first_mb']:.0f} / {p['rss_last_mb']:.0f}"
                f" / {p['rss_max_mb']:.0f} | {p['growth_mb_per_min']:.2f} "
                f"| {p['growth_mb_per_hour']:.0f} | {p['cpu_cores']:.2f} | {latency} |"
            )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=600.0, help="sim seconds")
    parser.add_argument("--speed", type=float, default=1.5)
    parser.add_argument("--every", type=float, default=2.0, help="wall s between samples")
    parser.add_argument("--quick", action="store_true", help="120 sim s (a smoke run)")
    parser.add_argument(
        "--variants", default=",".join(VARIANTS), help=f"comma-separated, of {list(VARIANTS)}"
    )
    args = parser.parse_args()
    duration = 120.0 if args.quick else args.duration
    report: dict[str, Any] = {"machine": machine(), "runs": []}
    for variant in args.variants.split(","):
        with tempfile.TemporaryDirectory(prefix="soak-") as tmp:
            report["runs"].append(run(variant, duration, args.speed, args.every, Path(tmp)))
    publish("soak" + ("_quick" if args.quick else ""), report, markdown(report))


if __name__ == "__main__":
    main()
