"""``field soak [FLEET] [--duration S] [--speed X]``: a long emulated run, judged.

Runs ``field sim`` on FLEET (default: the embedded default fleet) for ``--duration``
sim seconds without the centralized reference, samples every robot process's memory
and CPU meanwhile, and judges the run (``field.soak``): memory growth after the
warm-up, the nodes keeping up, no link degraded, estimates consistent, every process
ending cleanly. Writes ``soak.json`` and ``soak.md`` into the run directory next to
the sim's own outputs (``sim.log``: its console), prints the table and exits 0 when
the run passed, 1 when it failed (each failure printed), 2 when it could not start.

Memory settles slowly (the SLAM window fills in its first 40 sim s, allocator and
caches for minutes after): judge growth on runs of the default length or longer. On
the default fleet at 1.5x, the lidar robot's node grew 108 MB/h over the last two
thirds of a 360 s run (measured once, by hand) and -37 MB/h over those of the 600 s
run in benchmarks/results/soak.md.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from field.sim import DEFAULT_FLEET, ROOT, progress_sim_time
from field.soak import Criteria, ProcessSampler, growth, judge, markdown, node_backlog, report


def run(args: argparse.Namespace) -> int:
    fleet = Path(args.fleet).resolve() if args.fleet else DEFAULT_FLEET
    if not fleet.is_file():
        print(f"field soak: no fleet config at {fleet}", file=sys.stderr)
        return 2
    run_dir = Path(args.run_dir or f"runs/soak-{time.strftime('%Y%m%d-%H%M%S')}").resolve()
    run_dir.mkdir(parents=True, exist_ok=True)
    criteria = Criteria(args.max_growth_mb_per_h, args.max_lag_s, args.max_nees, args.warmup)
    cmd = [sys.executable, "-m", "field.cli", "sim", str(fleet), "--run-dir", str(run_dir),
           "--duration", f"{args.duration:g}", "--speed", f"{args.speed:g}",
           "--no-reference"]  # fmt: skip
    print(f"field soak: {args.duration:g} sim s at {args.speed:g}x, run directory {run_dir}")
    with (run_dir / "sim.log").open("w") as out:
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT)
        sampler = ProcessSampler(proc.pid, args.every)
        try:
            code = _wait(proc, run_dir / "sim.log", args.duration)
        except KeyboardInterrupt:
            proc.terminate()  # field sim stops its robots and sim_hw gracefully
            code = proc.wait()
        series = sampler.stop()
    processes = {name: growth(rows, criteria.warmup) for name, rows in sorted(series.items())}
    robots = sorted(n for n in processes if "/" not in n)
    backlogs = {
        r: node_backlog(run_dir / r / "run.mcap", r)
        for r in robots
        if (run_dir / r / "run.mcap").is_file()
    }
    summary_path = run_dir / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else None
    verdict = judge(processes, backlogs, summary, {"field sim": code}, criteria)
    result = report(processes, backlogs, verdict, criteria)
    result.update(duration_sim_s=args.duration, speed=args.speed, fleet=str(fleet))
    (run_dir / "soak.json").write_text(json.dumps(result, indent=2))
    text = markdown(result, f"Soak: {args.duration:g} sim s at {args.speed:g}x of {fleet.name}")
    (run_dir / "soak.md").write_text(text)
    print(text)
    return 0 if verdict.passed else 1


def _wait(proc: subprocess.Popen[bytes], log: Path, duration: float) -> int:
    """Wait for ``field sim``; its sim time (its log's progress lines) as a progress bar
    (a plain line a minute when stderr is not a terminal)."""
    from field.progress import progress  # rich: loaded when used, not by `field --help`

    with progress("field soak: sim time", duration, "s", plain_every_s=60.0) as update:
        while True:
            code = proc.poll()
            if code is None:
                time.sleep(2.0)
            sim_s = progress_sim_time(log.read_text(errors="replace"))
            if sim_s is not None:
                update(sim_s)
            if code is not None:  # read once more after it ended: where it got to
                return code


def register(parser: argparse.ArgumentParser) -> None:
    d = Criteria()
    parser.add_argument("fleet", nargs="?", help="fleet config (default: the embedded default)")
    parser.add_argument(
        "--duration", type=float, default=600.0,
        help="sim seconds (600; shorter runs still see memory settling)",
    )  # fmt: skip
    parser.add_argument("--speed", type=float, default=1.5, help="sim s per wall s (1.5)")
    parser.add_argument("--every", type=float, default=2.0, help="wall s between samples (2)")
    parser.add_argument("--run-dir", help="run directory (default runs/soak-<time>)")
    parser.add_argument(
        "--max-growth-mb-per-h", type=float, default=d.max_growth_mb_per_h,
        help=f"RSS growth allowed per process after the warm-up ({d.max_growth_mb_per_h:g})",
    )  # fmt: skip
    parser.add_argument(
        "--max-lag-s", type=float, default=d.max_lag_s,
        help=f"node time minus SLAM's watermark allowed ({d.max_lag_s:g} s)",
    )  # fmt: skip
    parser.add_argument(
        "--max-nees", type=float, default=d.max_nees_mean,
        help=f"mean NEES per robot and target allowed (4-D; {d.max_nees_mean:g})",
    )  # fmt: skip
    parser.add_argument(
        "--warmup", type=float, default=d.warmup,
        help="fraction of the run left out of the growth slope (1/3)",
    )  # fmt: skip
    parser.set_defaults(func=run)
