"""``python -m sim_hw [SCENARIO] [--speed X] [--duration S]``: run the emulated hardware.

Builds the world and devices of the scenario (default: ``sim_hw/scenarios/default.yaml``),
prints one line per device with the URL its driver takes, runs until the duration
is reached or SIGINT/SIGTERM arrives, then shuts everything down cleanly.
Exit status: 0 on a clean run, 1 if an emulator failed, 2 for a bad scenario.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from types import FrameType

from sim_hw.runner import Runner
from sim_hw.scenario import DEFAULT_SCENARIO, ScenarioError, load_scenario


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim_hw", description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default=str(DEFAULT_SCENARIO), help="scenario YAML")
    parser.add_argument("--speed", type=float, help="sim seconds per wall second (0: max)")
    parser.add_argument("--duration", type=float, help="sim seconds to run (default: scenario)")
    parser.add_argument(
        "--hold",
        action="store_true",
        help="hold sim time at 0 until every robot's fleet/<id>/alive token is up",
    )
    parser.add_argument("--truth", help="write ground truth as JSON lines to this file")
    parser.add_argument(
        "--progress",
        action="store_true",
        help="while sim time moves, print 'sim_hw: sim time T s' about once a second",
    )
    parser.add_argument(
        "--linger",
        action="store_true",
        help="at the end keep the devices up (time stopped) until SIGTERM, so "
        "clients can shut down first",
    )
    args = parser.parse_args(argv)
    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.speed is not None and args.speed < 0:
        parser.error("--speed must be >= 0")
    runner = Runner(
        scenario, speed=args.speed, duration_s=args.duration, hold=args.hold, truth_path=args.truth
    )

    signalled = threading.Event()

    def _on_signal(signum: int, _frame: FrameType | None) -> None:
        print(f"sim_hw: {signal.Signals(signum).name}, stopping", flush=True)
        signalled.set()
        runner.stop()

    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    try:
        endpoints = runner.start()
        speed = "max" if runner.speed == 0 else f"{runner.speed:g}x"
        print(f"sim_hw: scenario {scenario.name!r}, {runner.duration_s:g} s at {speed}", flush=True)
        for e in endpoints:
            print(f"sim_hw: {e.robot:<8} {e.device:<10} {e.url}", flush=True)
        print("sim_hw: holding" if args.hold else "sim_hw: running", flush=True)
        shown, polls = 0.0, 0
        while not runner.wait(0.2):
            polls += 1
            if args.progress and polls % PROGRESS_POLLS == 0 and runner.world.now() != shown:
                shown = runner.world.now()
                print(f"sim_hw: sim time {shown:.3f} s", flush=True)
        if args.linger and not signalled.is_set() and runner.error is None:
            print(
                f"sim_hw: finished at sim time {runner.world.now():.3f} s{_pace(runner)}; "
                "devices stay up until SIGTERM",
                flush=True,
            )
            signalled.wait()
    finally:
        runner.close()
    if runner.error is not None:
        print(f"sim_hw: emulator failed: {runner.error!r}", file=sys.stderr)
        return 1
    lag = runner.clock.max_lag_s if runner.clock is not None else 0.0
    print(
        f"sim_hw: stopped at sim time {runner.world.now():.3f} s (max lag {lag:.3f} s)", flush=True
    )
    return 0


#: ``--progress`` prints every this many 0.2 s polls (about once a wall second)
PROGRESS_POLLS = 5

#: below this share of the speed asked for, the finish line says the machine was short
SLOW_SHARE = 0.9


def _pace(runner: Runner) -> str:
    """`` in W s of wall time (A.AAx of S.Sx asked)`` and, when A is well below S, why:
    how fast sim time really ran, which a busy machine makes slower than asked."""
    clock = runner.clock
    achieved = clock.achieved_speed if clock is not None else None
    if clock is None or achieved is None:
        return ""
    text = f" in {clock.wall_elapsed_s:.1f} s of wall time ({achieved:.2f}x"
    if runner.speed == 0:
        return text + ", as fast as it could)"
    text += f" of {runner.speed:g}x asked)"
    if achieved < SLOW_SHARE * runner.speed:
        text += " - this machine could not keep up (busy, or give a lower --speed)"
    return text


if __name__ == "__main__":
    sys.exit(main())
