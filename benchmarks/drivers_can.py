"""Throughput of the Lynx codec (drivers/lynx.py): frames/s decoded and encoded.

Writes benchmarks/results/drivers_can.json and .md with the machine description.
Run: ``.venv/bin/python benchmarks/drivers_can.py [--frames N] [--repeats R]``.
The median of R runs is reported; each run handles N frames.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import _paths  # noqa: F401  (before any project import: see _paths.py)

from drivers import lynx
from drivers.lynx import FeedbackIndex, MessageId, StatusIndex
from field.machine import machine

RESULTS = Path(__file__).parent / "results"


def mixed_frames(n: int) -> list[tuple[int, bytes]]:
    """One A300 cycle mix: 4 feedback frames per joint per 50 Hz, 7 status per 20 Hz."""
    cycle: list[tuple[int, bytes]] = []
    for joint in lynx.A300_JOINTS:
        for index in FeedbackIndex:
            cycle.append(
                (
                    lynx.arbitration_id(MessageId.FEEDBACK, joint.can_id),
                    lynx.encode_feedback(index, 1.25),
                )
            )
        for index in StatusIndex:
            cycle.append(
                (lynx.arbitration_id(MessageId.STATUS, joint.can_id), lynx.encode_status(index, 3))
            )
    return [cycle[i % len(cycle)] for i in range(n)]


def rate(fn: Callable[[], int], repeats: int) -> float:
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        count = fn()
        rates.append(count / (time.perf_counter() - t0))
    return statistics.median(rates)


def measure(n_frames: int = 200_000, repeats: int = 5) -> dict[str, float]:
    """Frames/s of the Lynx codec (also used by benchmarks/drivers.py)."""
    frames = mixed_frames(n_frames)
    known = frozenset(j.can_id for j in lynx.A300_JOINTS)
    speeds = [0.001 * i for i in range(n_frames)]

    def decode() -> int:
        for arb, data in frames:
            lynx.decode(arb, data, known_can_ids=known)
        return len(frames)

    def encode_demand() -> int:
        arb = lynx.arbitration_id
        for v in speeds:
            arb(MessageId.VELOCITY_DEMAND, 101)
            lynx.encode_velocity_demand(v)
        return len(speeds)

    def encode_feedback() -> int:
        for v in speeds:
            lynx.encode_feedback(FeedbackIndex.TRAVEL, v)
        return len(speeds)

    return {
        "decode_mixed_feedback_status": rate(decode, repeats),
        "encode_velocity_demand_with_id": rate(encode_demand, repeats),
        "encode_feedback": rate(encode_feedback, repeats),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=200_000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    results = measure(args.frames, args.repeats)
    report = {
        "benchmark": "drivers_can codec",
        "frames_per_run": args.frames,
        "repeats": args.repeats,
        "frames_per_s": results,
        "machine": machine(),
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "drivers_can.json").write_text(json.dumps(report, indent=2) + "\n")
    m = report["machine"]
    lines = [
        "# Lynx CAN codec throughput",
        "",
        f"Machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, "  # type: ignore[index]
        f"1-min load {m['load_avg_1m']:.2f} (shared machine).",
        "",  # type: ignore[index]
        f"{args.frames} frames per run, median of {args.repeats} runs.",
        "",
        "| operation | frames/s |",
        "|---|---|",
        *(f"| {name} | {value:,.0f} |" for name, value in results.items()),
    ]
    (RESULTS / "drivers_can.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
