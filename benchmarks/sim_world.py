"""Cost of the emulated world: ray casting (sim_hw/geometry.py) and world stepping.

Raycasts the default scenario's hall (4 room walls + 1 wall, 3 boxes, 3 cylinders,
ground) with VLP-16-sized batches (384 rays = one data packet) and with one full
revolution (28 800 rays), and steps the world with both robots driving.
Writes benchmarks/results/sim_world.json and .md with the machine description.
Run: ``.venv/bin/python benchmarks/sim_world.py [--repeats R]`` (median of R runs).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import _paths  # noqa: F401  (before any project import: see _paths.py)
import numpy as np

from field.machine import machine
from sim_hw.scenario import load_scenario
from sim_hw.world import World

RESULTS = Path(__file__).parent / "results"


def rays(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    az = rng.uniform(-np.pi, np.pi, n)
    el = np.deg2rad(rng.choice(np.arange(-15, 16, 2), n))
    d = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)
    return np.tile([-5.0, 0.0, 0.6], (n, 1)), d


def seconds(fn: Callable[[], object], loops: int, repeats: int) -> float:
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(loops):
            fn()
        runs.append((time.perf_counter() - t0) / loops)
    return statistics.median(runs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    world = World.from_scenario(load_scenario())
    rng = np.random.default_rng(0)
    rows = []
    for n, loops in ((384, 200), (28_800, 5)):
        o, d = rays(n, rng)
        s = seconds(lambda o=o, d=d: world.raycast(o, d, 100.0), loops, args.repeats)
        rows.append({"case": f"raycast {n} rays", "ms_per_call": s * 1e3, "rays_per_s": n / s})
    for rid in world.robot_ids():
        world.set_wheel_speeds(rid, 3.0, 4.0)
    clock = iter(np.arange(1, 10_000_000) * 0.005)
    s = seconds(lambda: world.step(next(clock)), 400, args.repeats)
    rows.append({"case": "world.step 5 ms (2 robots, 5 targets)", "ms_per_call": s * 1e3,
                 "rays_per_s": None})  # fmt: skip
    result = {"benchmark": "sim_world", "machine": machine(), "repeats": args.repeats,
              "results": rows}  # fmt: skip
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "sim_world.json").write_text(json.dumps(result, indent=2) + "\n")
    lines = ["| case | ms per call | rays/s |", "|---|---|---|"]
    for r in rows:
        per_s = f"{r['rays_per_s']:,.0f}" if r["rays_per_s"] else "-"
        lines.append(f"| {r['case']} | {r['ms_per_call']:.3f} | {per_s} |")
    m = result["machine"]
    lines.append(
        f"\n{m['cpu']}, {m['cores']} cores, Python {m['python']}, numpy "
        f"{m['numpy']}, load {m['load_avg_1m']:.2f}; median of {args.repeats} runs."
    )
    (RESULTS / "sim_world.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
