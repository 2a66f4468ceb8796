"""``field sim [FLEET] [--speed X] [--duration S] [--json PATH]``: an emulated fleet run.

With no FLEET it runs the embedded default (``launch_configs/sim_default.yaml``):
sim_hw plus two robots with different SLAM engines, five targets of which three are
seen by both, over real transports (python-can-remote CAN, MAVLink over TCP, VLP-16
over UDP, Zenoh). After the run it solves the centralized reference from what the
robots measured (``field.reference``: each robot builds its input while it runs, else it
is rebuilt from its log; ``--no-reference`` skips it). It prints a table per robot
and target (RMSE vs truth, RMSE vs the centralized reference, NEES) and the bytes
exchanged versus sending the whole state, writes the run directory
(``runs/sim-<time>/``: truth, each robot's log, config and reference input, the fleet
log, the summary) and the report, and exits 0 when every process ended cleanly.
"""

from __future__ import annotations

import argparse
import io
import json
import sys
import time
from pathlib import Path
from typing import Any

from field.config import ConfigError
from field.reference_feed import DRAIN_S, input_source
from field.sim import (
    DEFAULT_FLEET,
    PROGRESS_LABEL,
    SIM_HW_NICE,
    SIM_TIME,
    SimError,
    SimProcesses,
    launch,
)
from field.summary import robot_records, summarize, write_fleet_log

#: seconds the robots have to stop: they may finish the reference's input first
STOP_S = DRAIN_S + 30.0


def _table(summary: dict) -> str:
    from rich.console import Console
    from rich.table import Table

    table = Table(title="targets: decentralized estimates vs truth and the centralized reference")
    columns = ("robot", "target", "RMSE vs truth (m)", "RMSE vs centralized (m)",
               "NEES mean (4-D)", "estimates")  # fmt: skip
    for col in columns:
        table.add_column(col)
    for robot, targets in summary["robots"].items():
        for tid, row in targets.items():
            central = row["rmse_vs_centralized"]
            table.add_row(
                robot,
                tid,
                f"{row['rmse_vs_truth']:.3f}",
                "-" if central is None else f"{central:.3f}",
                f"{row['nees_mean']:.2f}",
                str(row["estimates"]),
            )
    for tid, row in summary.get("centralized", {}).items():
        rmse = row["rmse_vs_truth"]
        table.add_row("centralized", tid, "-" if rmse is None else f"{rmse:.3f}", "-", "-", "-")
    links = Table(title="links: bytes sent vs sending the whole state")
    for col in ("link", "messages", "bytes", "homogeneous", "saved", "rejected"):
        links.add_column(col)
    for name, row in summary["links"].items():
        saved = 1 - row["bytes"] / row["bytes_homogeneous"] if row["bytes_homogeneous"] else 0
        links.add_row(
            name,
            str(row["messages"]),
            str(row["bytes"]),
            str(row["bytes_homogeneous"]),
            f"{100 * saved:.1f} %",
            str(row["rejected"]),
        )
    console = Console(record=True, width=100, file=io.StringIO())
    console.print(table)
    console.print(links)
    reference_s = summary.get("reference_s")
    console.print(
        f"wall {summary['wall_s']:.1f} s for {summary['sim_s']:.1f} s of sim time"
        + (f" (+ {reference_s:.1f} s for the centralized reference)" if reference_s else "")
    )
    return console.export_text()


def solve_reference(
    run_dir: Path, robots: list[str]
) -> tuple[dict[str, Any] | None, float, str | None]:
    """(reference, seconds, error): a failure is reported on stderr and returned, so the
    run's summary, fleet log and report are still written (and the exit code says it)."""
    from field.reference import solve

    started = time.monotonic()
    try:
        reference, error = solve(run_dir, robots), None
    except Exception as err:  # reported, returned, and in the summary: not swallowed
        reference, error = None, f"{type(err).__name__}: {err}"
        print(f"field sim: the centralized reference failed: {error}", file=sys.stderr)
    return reference, round(time.monotonic() - started, 3), error


def follow(procs: SimProcesses) -> None:
    """Echo sim_hw's output until the scenario ended; its sim time as a progress bar
    (field/progress.py: a plain line every 10 s when stderr is not a terminal)."""
    from field.progress import progress

    started: tuple[float, float] | None = None  # (wall, sim) when sim time first moved
    with progress(PROGRESS_LABEL, procs.duration_s, "s") as update:
        for line in procs.sim.stdout or ():
            if tick := SIM_TIME.match(line):
                sim_s, now = float(tick.group(1)), time.monotonic()
                started = started or (now, sim_s)
                rate = (sim_s - started[1]) / (now - started[0]) if now > started[0] else 0.0
                update(sim_s, f"({rate:.2f}x)" if rate else "")
                continue
            if "devices stay up until SIGTERM" in line:
                update(procs.duration_s)  # the end (its last tick line came before)
                print(line.rstrip(), flush=True)
                break  # robots stop first (graceful), then sim_hw
            print(line.rstrip(), flush=True)  # sim_hw reports until the scenario ends


def run(args: argparse.Namespace) -> int:
    fleet_path = Path(args.fleet) if args.fleet else DEFAULT_FLEET
    run_dir = Path(args.run_dir or f"runs/sim-{time.strftime('%Y%m%d-%H%M%S')}").resolve()
    t0 = time.monotonic()
    live_inputs = args.reference and args.reference_inputs
    try:
        procs, fleet = launch(
            fleet_path, run_dir, speed=args.speed, duration=args.duration,
            sim_nice=args.sim_nice, reference=live_inputs,
        )  # fmt: skip
    except (ConfigError, SimError) as err:
        print(f"field sim: {err}", file=sys.stderr)
        return 2
    print(f"field sim: {len(procs.robots)} robots, run directory {run_dir}", flush=True)
    try:
        follow(procs)
    finally:
        codes = procs.terminate(robots_timeout=STOP_S if live_inputs else None)
    wall = time.monotonic() - t0
    robots = [r.id for r in fleet.robots]
    failed = {name: code for name, code in codes.items() if code != 0}
    if failed:
        print(
            f"field sim: processes failed: {failed} (logs in {run_dir}/*/process.log)",
            file=sys.stderr,
        )
    reference, reference_s, reference_error = None, None, None
    sources: dict[str, str] = {}
    if args.reference and not failed:
        sources = {r: input_source(run_dir / r) for r in robots}
        shown = ", ".join(f"{r} {how}" for r, how in sources.items())
        print(f"field sim: solving the centralized reference (inputs: {shown})", flush=True)
        reference, reference_s, reference_error = solve_reference(run_dir, robots)
    records = robot_records(run_dir, robots)
    summary = summarize(run_dir, robots, wall, reference, records)
    summary["reference_s"] = reference_s
    summary["reference_inputs"] = sources
    if reference_error:
        summary["reference_error"] = reference_error
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=2))
    write_fleet_log(run_dir, robots, records)
    (run_dir / "config.yaml").write_text(fleet_path.read_text())
    print(_table(summary))
    from field.review_report import write_report

    print(f"report: {write_report(run_dir, None)}")
    print(f"field sim: done in {time.monotonic() - t0:.1f} s of wall time")
    return 1 if failed or reference_error else 0


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("fleet", nargs="?", help="fleet config (default: the embedded default)")
    parser.add_argument("--speed", type=float, help="sim seconds per wall second (0: max)")
    parser.add_argument("--duration", type=float, help="sim seconds (default: the scenario's)")
    parser.add_argument("--run-dir", help="run directory (default runs/sim-<time>)")
    parser.add_argument(
        "--sim-nice",
        type=int,
        default=SIM_HW_NICE,
        help=f"niceness of the emulated hardware process (default {SIM_HW_NICE}; 0: none)",
    )
    parser.add_argument("--json", help="also write the summary as JSON to this path")
    parser.add_argument(
        "--reference",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="solve the centralized reference (one batch problem over every robot's SLAM "
        "factors and detections, from a fresh engine each robot feeds while it runs) for "
        "rmse_vs_centralized (default; about 1 s after the 120 s default run, whose robots "
        "then take about 0.1 core each for it); --no-reference skips it",
    )
    parser.add_argument(
        "--reference-inputs",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="with --reference: the robots build its inputs while they run (default: "
        "each feeds a fresh engine in a worker process of its own); "
        "--no-reference-inputs rebuilds them from the logs after the run instead (about "
        "25 s more for the default run, the same result)",
    )
    parser.set_defaults(func=run)
