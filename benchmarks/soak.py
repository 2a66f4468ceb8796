"""Soak benchmark: memory and CPU of each robot node over a long emulated run (issue 5).

Runs ``field soak`` (field/soak.py: ``field sim`` on the default fleet, every robot
process's RSS and CPU sampled, the run judged) for ``--duration`` sim seconds
(default 600 at the default 1.5x), once per variant (``VARIANTS``: as configured,
with the SLAM engines' sliding window off, and with glibc's malloc limited to 2 arenas),
and reports per process: RSS at the first
and last sample, the growth rate (least-squares slope of RSS after the first third of
the run) in MB per hour, CPU in cores; per node its lag and, from the run log, its
in-node detection latency (``field.latency``: queue + hold, p50 / p99, last window);
and the soak's verdict (``field soak``'s criteria: a variant may fail them, that is
what the criteria are for).

``.venv/bin/python benchmarks/soak.py [--duration 600] [--quick]`` writes
benchmarks/results/soak.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import _paths  # noqa: F401  (before any project import: see _paths.py)
from _fleet import fleet_copy
from _results import publish

from field.latency import read_latency
from field.machine import machine
from field.soak import process_cells

ROOT = Path(__file__).resolve().parents[1]

#: variant -> what it changes in every robot's config sections (benchmarks/_fleet.py)
VARIANTS: dict[str, dict[str, dict[str, Any]]] = {
    "default": {},
    "no SLAM window": {"slam": {"params": {"window_s": None}}},
    "MALLOC_ARENA_MAX=2": {},
}
#: variant -> environment of its processes (glibc reads MALLOC_ARENA_MAX at start-up:
#: at most 2 malloc arenas instead of 8 per core, for the nodes' many threads)
ENVIRONMENT: dict[str, dict[str, str]] = {"MALLOC_ARENA_MAX=2": {"MALLOC_ARENA_MAX": "2"}}


def run(variant: str, duration: float, speed: float, every: float, tmp: Path) -> dict[str, Any]:
    run_dir = tmp / "run"
    fleet = fleet_copy(tmp / "fleet.yaml", robot_sections=VARIANTS[variant])
    cmd = [sys.executable, "-m", "field.cli", "soak", str(fleet), "--speed", f"{speed:g}",
           "--duration", f"{duration:g}", "--every", f"{every:g}",
           "--run-dir", str(run_dir)]  # fmt: skip
    env = {**os.environ, **ENVIRONMENT.get(variant, {})}
    code = subprocess.run(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, check=False).returncode
    if code not in (0, 1):  # 1: it ran and failed its criteria (reported)
        raise SystemExit(f"field soak exited with {code}; see {run_dir}")
    soak = json.loads((run_dir / "soak.json").read_text())
    for robot in soak["backlog"]:
        lat = read_latency(run_dir / robot / "run.mcap", robot)
        soak["processes"][robot]["latency_total_ms"] = lat.get("total", {})
    return {"variant": variant, **soak}


def markdown(report: dict[str, Any]) -> str:
    m, first = report["machine"], report["runs"][0]
    lines = [
        "# Soak: memory and CPU of the robot nodes over a long emulated run",
        "",
        f"Machine: {m['cpu']}, {m['cores']} cores (shared), Python {m['python']}, "
        f"{m['platform']}; 1-min load at start {m['load_avg_1m']:.2f}. `field soak` on "
        f"the default fleet, {first['duration_sim_s']:g} sim s at {first['speed']:g}x, "
        "the variants one after the other; growth: least-squares slope of RSS after the "
        "first third of the run; lag: node time minus the SLAM watermark (`backlog` "
        "health, each node second); latency: detection queued to its estimate published "
        "(`field.latency` `total`, the node's last window of 2048 detections).",
        "",
        "| variant | process | RSS first / last / max (MB) | growth (MB/h) | CPU (cores) "
        "| lag p50 / max (s) | in-node latency p50 / p99 (ms) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in report["runs"]:
        for name, p in r["processes"].items():
            lat = p.get("latency_total_ms", {})
            latency = f"{lat['p50_ms']:.1f} / {lat['p99_ms']:.1f}" if "p99_ms" in lat else "-"
            cells = [r["variant"], name, *process_cells(p, r["backlog"].get(name)), latency]
            lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "| variant | soak verdict (`field soak` criteria) |", "|---|---|"]
    for r in report["runs"]:
        verdict = "passed" if r["passed"] else "failed: " + "; ".join(r["failures"])
        lines.append(f"| {r['variant']} | {verdict} |")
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
