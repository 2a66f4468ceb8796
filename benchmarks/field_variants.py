"""A/B of ``field sim`` run options on this machine: the nodes' in-process latency.

This shared 2-core machine varies about 2x between consecutive identical runs, so a
variant is judged over alternating repetitions (A, B, A, B, ...), never one run each.
Each run is ``field sim`` of the default fleet at the given speed; from each robot's
last ``latency`` health record (field/latency.py) it takes the detection total, wait
and process percentiles, and the lidar scans the node skipped (``backlog`` record).

Variants: ``sim_nice`` — sim_hw at niceness 5 (the default) vs 0 (``--sim-nice``);
``switch 20 ms`` — every robot process with a 20 ms GIL switch interval instead of
the default (Python's) 5 ms (``runtime.gil_switch_interval_s``); ``no raw
recording`` — the robots do not log raw device bytes (``logging.record_raw: false``;
such a log cannot be replayed): what the recorder's writes from the reader threads
cost; ``estimator nice -10`` / ``estimator realtime`` — every node's estimator thread
at niceness −10 / ``SCHED_FIFO`` priority 10 (``runtime.estimator_nice`` /
``estimator_realtime``, field/priority.py; need CAP_SYS_NICE) (all four through a
copy of the default fleet config with those sections set);
``husky1 own core`` — the default run with husky1's node and its SLAM worker on one CPU
and everything else (sim_hw, husky2, ``field sim``) on another, as on the fleet, where
every robot has its own computer (Linux CPU affinity; needs 2 CPUs); ``husky1 own core,
realtime`` — that, with every estimator thread at ``SCHED_FIFO`` 10; ``…, camera`` — that,
with the emulated detectors taking 50 ms (a camera detector's latency: SLAM has the
robot's data for a detection's instant when it arrives); ``camera`` — the default run
with those 50 ms detectors, normal scheduling, no pinning; ``realtime, camera`` — that
with every estimator thread at ``SCHED_FIFO`` 10 (as the robot configs run it); ``realtime,
zenoh realtime, camera`` — that with each robot's Zenoh threads at ``SCHED_FIFO`` 11
(``runtime.zenoh_realtime``); ``…, device process, camera`` — that with the drivers in
each robot's device process (``runtime.device_process``, field/device_host.py);
``robot configs, camera`` — the runtime section of launch_configs/husky1.yaml (the
estimator, Zenoh's threads and the node's other threads at ``SCHED_FIFO``), and
``robot configs, device process, camera`` that with the device process. Each
run's output
is in ``<run dir>/field-sim.out``.

``.venv/bin/python benchmarks/field_variants.py [--repeats N] [--duration S] [--speed X]
[--variants NAME ...] [--results NAME]``
writes benchmarks/results/field_variants.{json,md} (or ``NAME.{json,md}``, to keep
an earlier comparison; the committed ``field_variants`` holds a run of every variant,
``field_variants_detection_path`` one of ``camera`` against ``realtime, camera``).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import _paths  # noqa: F401  (before any project import: see _paths.py)
import numpy as np
from _fleet import fleet_copy
from _procs import Pinner, two_cpus
from _results import publish

from field.config import RuntimeConfig, load_robot_config
from field.latency import read_latency
from field.machine import machine
from field.priority import PriorityError, check_priority
from field.recorder import read_log

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = ("husky1", "husky2")
VARIANTS: dict[str, list[str]] = {
    "sim_nice 5": ["--sim-nice", "5"],
    "sim_nice 0": ["--sim-nice", "0"],
    "husky1 own core": [],
    "switch 20 ms": [],
    "no raw recording": [],
    "estimator nice -10": [],
    "estimator realtime": [],
    "husky1 own core, realtime": [],
    "husky1 own core, realtime, camera": [],
    "camera": [],
    "realtime, camera": [],
    "realtime, zenoh realtime, camera": [],
    "realtime, zenoh realtime, device process, camera": [],
    "robot configs, camera": [],
    "robot configs, device process, camera": [],
}
#: variant -> config sections every robot of the default fleet gets
#: the runtime section of the robot configs (launch_configs/husky1.yaml), as they set it
ROBOT_CONFIGS: dict[str, dict[str, Any]] = {
    "runtime": load_robot_config(ROOT / "launch_configs" / "husky1.yaml").runtime.model_dump(
        exclude_defaults=True
    )
}
SECTIONS: dict[str, dict[str, dict[str, Any]]] = {
    "switch 20 ms": {"runtime": {"gil_switch_interval_s": 0.02}},
    "no raw recording": {"logging": {"record_raw": False}},
    "estimator nice -10": {"runtime": {"estimator_nice": -10}},
    "estimator realtime": {"runtime": {"estimator_realtime": 10}},
    "husky1 own core, realtime": {"runtime": {"estimator_realtime": 10}},
    "husky1 own core, realtime, camera": {"runtime": {"estimator_realtime": 10}},
    "realtime, camera": {"runtime": {"estimator_realtime": 10}},
    "realtime, zenoh realtime, camera": {
        "runtime": {"estimator_realtime": 10, "zenoh_realtime": 11}
    },
    "realtime, zenoh realtime, device process, camera": {
        "runtime": {"estimator_realtime": 10, "zenoh_realtime": 11, "device_process": True}
    },
    "robot configs, camera": ROBOT_CONFIGS,
    "robot configs, device process, camera": {
        "runtime": {**ROBOT_CONFIGS["runtime"], "device_process": True}
    },
}
#: variant -> the emulated detectors' latency (s; sim_hw/detector.py ``latency_s``)
DETECTOR_LATENCY = {
    "husky1 own core, realtime, camera": 0.05,
    "camera": 0.05,
    "realtime, camera": 0.05,
    "realtime, zenoh realtime, camera": 0.05,
    "realtime, zenoh realtime, device process, camera": 0.05,
    "robot configs, camera": 0.05,
    "robot configs, device process, camera": 0.05,
}
#: variant -> the robot given CPU 1 to itself (with its child processes)
OWN_CORE = {
    "husky1 own core": "husky1",
    "husky1 own core, realtime": "husky1",
    "husky1 own core, realtime, camera": "husky1",
}


SERIES = ("total", "wait", "process", "event_wall", "event_cpu", "event_offcpu", "event_runq",
          "event_blocked", "handoff")  # fmt: skip


def node_record(log: Path, robot: str) -> dict[str, float]:
    """Detection total / wait / process percentiles (the robot's last ``latency`` record)
    and the lidar scans it skipped (its last ``backlog`` record)."""
    out = {
        f"{series}/{stat}": value
        for series, stats in read_latency(log, robot).items()
        if series in SERIES
        for stat, value in stats.items()
    }
    out["scans_skipped"] = 0
    for m in read_log(log, {f"/{robot}/diagnostics"}):
        for s in m.message.status:
            if s.name == f"{robot}/backlog":
                values = {kv.key: kv.value for kv in s.values}
                out["scans_skipped"] = int(values.get("scans_skipped", 0))
    return out


def _fleet(variant: str, run_dir: Path) -> list[str]:
    """The fleet config argument of ``field sim`` for ``variant`` (none: the default)."""
    sections, latency = SECTIONS.get(variant), DETECTOR_LATENCY.get(variant, 0.0)
    if sections is None and not latency:
        return []
    path = run_dir / "fleet.yaml"
    return [str(fleet_copy(path, robot_sections=sections, detector_latency_s=latency))]


def run(variant: str, speed: float, duration: float, run_dir: Path) -> dict[str, Any]:
    shutil.rmtree(run_dir, ignore_errors=True)
    run_dir.mkdir(parents=True)
    cmd = [sys.executable, "-m", "field.cli", "sim", *_fleet(variant, run_dir),
           "--speed", str(speed),
           "--duration", str(duration), "--run-dir", str(run_dir), "--no-reference",
           *VARIANTS[variant]]  # fmt: skip
    robot = OWN_CORE.get(variant)
    rest, own = two_cpus() if robot else (0, 0)
    deadline = time.monotonic() + duration / speed + 600
    with (run_dir / "field-sim.out").open("w") as out:  # a file: a pipe nobody reads fills
        proc = subprocess.Popen(
            cmd, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT,
            preexec_fn=(lambda: os.sched_setaffinity(0, {rest})) if robot else None,
        )  # fmt: skip
        pinner = Pinner(proc.pid, robot, own) if robot is not None else None
        if pinner is not None:
            pinner.start()
        try:
            while proc.poll() is None:
                if time.monotonic() > deadline:
                    raise RuntimeError(f"field sim still running after {deadline:.0f} s")
                time.sleep(0.5)
        finally:
            pinned = pinner.stop() if pinner is not None else set()
            if proc.poll() is None:  # an error here: stop field sim (it stops its children)
                proc.terminate()
                proc.wait(30)
    if proc.returncode != 0:
        tail = (run_dir / "field-sim.out").read_text()[-3000:]
        raise RuntimeError(f"field sim failed ({proc.returncode}):\n{tail}")
    if robot is not None and not pinned:
        raise RuntimeError(f"variant {variant!r}: {robot}'s node process was never found")
    return {robot: node_record(run_dir / robot / "run.mcap", robot) for robot in ROBOTS}


def markdown(report: dict[str, Any]) -> str:
    m = report["machine"]
    lines = [
        "# field sim variants (alternating repetitions)",
        "",
        f"Machine: {m['cpu']}, {m['cores']} cores (shared), Python {m['python']}; "
        f"1-min load at start {m['load_avg_1m']:.2f}. Speed {report['speed']:g}, "
        f"{report['duration']:g} s of sim time per run, {report['repeats']} runs per variant.",
        "",
        "| variant | robot | total p50 (ms, per run) | total p99 (ms, per run) "
        "| median of p99 (ms) | wait p50 / process p50 (ms, median) "
        "| releasing event wall / CPU / off-CPU p99 (ms, median) "
        "| off-CPU: run queue / blocked p99 (ms, median) | handoff p99 (ms, median) "
        "| scans skipped (per run) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for variant, runs in report["runs"].items():
        for robot in ROBOTS:
            rows = [r[robot] for r in runs]

            def col(key: str, rows: list[dict[str, float]] = rows) -> str:
                return ", ".join(f"{r.get(key, float('nan')):.0f}" for r in rows)

            def med(key: str, rows: list[dict[str, float]] = rows) -> float:
                return float(np.median([r.get(key, np.nan) for r in rows]))

            lines.append(
                f"| {variant} | {robot} | {col('total/p50_ms')} | {col('total/p99_ms')} "
                f"| {med('total/p99_ms'):.0f} | {med('wait/p50_ms'):.1f} / "
                f"{med('process/p50_ms'):.1f} | {med('event_wall/p99_ms'):.1f} / "
                f"{med('event_cpu/p99_ms'):.1f} / {med('event_offcpu/p99_ms'):.1f} "
                f"| {med('event_runq/p99_ms'):.1f} / {med('event_blocked/p99_ms'):.1f} "
                f"| {med('handoff/p99_ms'):.1f} | {col('scans_skipped')} |"
            )
    lines += [
        "",
        "total = a detection queued for the estimator (by its receiving thread since "
        "detections have no reader thread, field/inputs.py; at its reader's put before) "
        "to its fast estimate published; wait = for "
        "SLAM's horizon; process = the releasing event's work; releasing event wall / CPU "
        "/ off-CPU = that event from its start to the publication, in wall time, in the "
        "estimator thread's CPU time, and their difference per detection (off a CPU: "
        "waiting for a CPU, the GIL, a lock or I/O; field/latency.py); run queue = the "
        "part of it the thread was runnable, waiting for a CPU (the kernel's run delay: "
        "other processes and threads), blocked = the rest (the GIL, a lock, I/O: this "
        "process's own threads); handoff = the detection's arrival to its reader "
        "thread's put (before total starts; 0 since there is no reader thread).",
        "",
    ]
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--duration", type=float, default=40.0)
    parser.add_argument("--speed", type=float, default=1.0)
    parser.add_argument("--work", default="/tmp/field-variants")
    parser.add_argument(
        "--results", default="field_variants",
        help="results name: benchmarks/results/<NAME>.{json,md} (keep earlier comparisons)",
    )  # fmt: skip
    parser.add_argument(
        "--variants", nargs="+", choices=list(VARIANTS), default=list(VARIANTS),
        help="which variants to alternate (default: all)",
    )  # fmt: skip
    args = parser.parse_args()
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    if any(v in OWN_CORE for v in args.variants):
        two_cpus()  # refuse before any run, not half-way
    for variant in args.variants:  # likewise a priority this process may not give
        runtime = SECTIONS.get(variant, {}).get("runtime")
        if runtime:
            try:
                check_priority(RuntimeConfig(**runtime))
            except PriorityError as err:
                raise SystemExit(f"variant {variant!r}: {err}") from err
    report: dict[str, Any] = {
        "machine": machine(),
        "speed": args.speed,
        "duration": args.duration,
        "repeats": args.repeats,
        "runs": {v: [] for v in args.variants},
    }
    for k in range(args.repeats):
        for variant in args.variants:
            run_dir = work / f"{variant.replace(' ', '')}-{k}"
            report["runs"][variant].append(run(variant, args.speed, args.duration, run_dir))
            print(f"{variant} run {k}: done", flush=True)
    publish(args.results, report, markdown(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
