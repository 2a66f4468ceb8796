"""All driver benchmarks in one run: decode rates and emulator capacity (issue 3).

Runs, each from its own module (one source per measurement):
- ``drivers_velodyne.measure``: VLP-16 decode packets/s (goal >= 15,000), receive path;
- ``drivers_mavlink.measure``: MAVLink messages/s through the driver (tlog and raw
  replay) and through bare pymavlink;
- ``drivers_can.measure``: Lynx CAN frames/s decoded and encoded;
- ``drivers_emulators.measure``: CPU fraction of the VLP-16 twin with the real World at
  754 packets/s, and of the autopilot and Lynx twins at their rates.

Writes benchmarks/results/drivers.json and drivers.md with the machine description.
Run: ``.venv/bin/python benchmarks/drivers.py [--quick]`` (about a minute; ``--quick``
shortens every run for a smoke check).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import _paths  # noqa: F401  (before any project import: see _paths.py)

HERE = Path(__file__).resolve().parent
# This script's name would shadow the ``drivers`` package: the repository root goes
# first on the path and the benchmark modules' folder last.
sys.path[:] = [str(HERE.parent), *(p for p in sys.path if Path(p or ".").resolve() != HERE),
               str(HERE)]  # fmt: skip

import drivers_can  # noqa: E402
import drivers_emulators  # noqa: E402
import drivers_mavlink  # noqa: E402
import drivers_velodyne  # noqa: E402

VLP16_DECODE_GOAL = 15_000.0
EMULATOR_GOAL = 0.5  # of one core, for one VLP-16 at 754 packets/s


def rows(r: dict) -> list[tuple[str, str, str]]:
    v, m, c, e = r["velodyne"], r["mavlink"], r["can"], r["emulators"]
    pct = "{:.1f} % of a core".format
    return [
        ("VLP-16 decode, one packet per call", f"{v['decode_single_packets_per_s']:,.0f} pkt/s",
         f">= {VLP16_DECODE_GOAL:,.0f}"),
        ("VLP-16 decode, batches of 76", f"{v['decode_batch_packets_per_s']:,.0f} pkt/s",
         f">= {VLP16_DECODE_GOAL:,.0f}"),
        ("VLP-16 receive path (parse + assemble)",
         f"{v['receive_path_packets_per_s']:,.0f} pkt/s", ""),
        ("MAVLink Autopilot.recv, tlog replay", f"{m['driver_msgs_per_s']:,.0f} msg/s", ""),
        ("MAVLink Autopilot.recv, raw chunks (live path)",
         f"{m['raw_replay_msgs_per_s']:,.0f} msg/s", ""),
        ("MAVLink pymavlink parse only", f"{m['pymavlink_parse_only_msgs_per_s']:,.0f} msg/s",
         ""),
        ("CAN decode (feedback + status mix)", f"{c['decode_mixed_feedback_status']:,.0f} fr/s",
         ""),
        ("CAN encode velocity demand + id", f"{c['encode_velocity_demand_with_id']:,.0f} fr/s",
         ""),
        ("CAN encode feedback", f"{c['encode_feedback']:,.0f} fr/s", ""),
        (f"VLP-16 twin, real World, {e['vlp16']['packets_per_s']:.0f} pkt/s paced",
         pct(100 * e["vlp16"]["cpu_fraction"]), f"< {100 * EMULATOR_GOAL:.0f} %"),
        ("VLP-16 twin, CPU per simulated second", pct(100 * e["vlp16"]["cpu_per_sim_s"]), ""),
        (f"Autopilot twin, {e['autopilot']['messages_per_s']:.0f} msg/s paced",
         pct(100 * e["autopilot"]["cpu_fraction"]), ""),
        (f"Lynx twin, {e['lynx']['frames_per_s']:.0f} frames/s paced",
         pct(100 * e["lynx"]["cpu_fraction"]), ""),
    ]  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short runs (smoke check)")
    args = parser.parse_args()
    results = {
        "velodyne": drivers_velodyne.measure(),
        "mavlink": drivers_mavlink.measure(10 if args.quick else 60, 1 if args.quick else 3),
        "can": drivers_can.measure(20_000 if args.quick else 200_000, 1 if args.quick else 5),
        "emulators": drivers_emulators.measure(1.0 if args.quick else 3.0),
    }
    machine = drivers_velodyne.machine()
    out = {"benchmark": "drivers", "quick": args.quick, "machine": machine, "results": results}
    results_dir = HERE / "results"
    results_dir.mkdir(exist_ok=True)
    (results_dir / "drivers.json").write_text(json.dumps(out, indent=2) + "\n")
    md = [
        "# Driver and emulator benchmarks (benchmarks/drivers.py)", "",
        f"Machine: {machine['cpu']}, {machine['cores']} cores, load {machine['load_avg_1m']}, "
        f"Python {machine['python']}, numpy {machine['numpy']}, {machine['platform']}. "
        "Shared machine: rates are best/median of a few runs; emulator fractions are "
        "process CPU time over wall time while paced to real time.", "",
        "| measure | value | goal |", "|---|---|---|",
        *(f"| {name} | {value} | {goal} |" for name, value, goal in rows(results)), "",
    ]  # fmt: skip
    (results_dir / "drivers.md").write_text("\n".join(md))
    print("\n".join(md))


if __name__ == "__main__":
    main()
