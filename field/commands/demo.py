"""``field demo``: fusion Monte Carlo on the 5T_3A chain, every mode vs centralized.

Prints, per mode and robot, the RMSE against the centralized estimate and against
truth, the target trace ratio tr P_ddf / tr P_cent at the last step, the robot's NEES
with its two-sided 95 % χ² bounds and the % of steps above the upper bound, and the
bytes per message with the share saved against homogeneous fusion (ddf-math §10-§12).
The growing-state augmented modes run a shorter horizon (their state grows each step).
"""

from __future__ import annotations

import argparse

DEFAULT_RUNS, DEFAULT_STEPS = 10, 30
QUICK_RUNS, QUICK_STEPS = 2, 6
AUGMENTED_STEPS = 10


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--runs", type=int, default=None, help=f"Monte Carlo runs M (default {DEFAULT_RUNS})"
    )
    parser.add_argument(
        "--steps", type=int, default=None, help=f"steps per run (default {DEFAULT_STEPS})"
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"M={QUICK_RUNS}, N={QUICK_STEPS}: a smoke run of every mode",
    )
    parser.set_defaults(func=_demo)


def _demo(args: argparse.Namespace) -> int:
    # imported here, not at module level: `field --help` loads every subcommand
    import numpy as np
    from rich.console import Console
    from rich.table import Table
    from threadpoolctl import threadpool_limits

    from estimation.fusion.accounting import homogeneous_bytes
    from estimation.scenarios.definitions import five_targets_chain
    from estimation.scenarios.fleet import AUGMENTED_MODES, MODES
    from estimation.scenarios.montecarlo import run_monte_carlo
    from field.progress import progress
    runs = args.runs or (QUICK_RUNS if args.quick else DEFAULT_RUNS)
    steps = args.steps or (QUICK_STEPS if args.quick else DEFAULT_STEPS)
    sc = five_targets_chain()
    console = Console(width=max(Console().width, 140))
    table = Table(title=f"{sc.name} chain r0-r1-r2: DDF vs centralized (seed 0)")
    table.add_column("mode", justify="left", no_wrap=True)
    for col in (
        "M×N",
        "robot",
        "RMSE/cent",
        "RMSE/truth",
        "trP/trPc (T)",
        "NEES",
        "95% bounds",
        ">UB %",
        "bytes/msg",
        "saved",
    ):
        table.add_column(col, justify="right", no_wrap=True)
    hom = homogeneous_bytes(sc.team_blocks)
    with threadpool_limits(1), progress("field demo", len(MODES), "modes") as update:
        for done, mode in enumerate(MODES):
            update(done, mode)
            n = min(steps, AUGMENTED_STEPS) if mode in AUGMENTED_MODES else steps
            res = run_monte_carlo(sc, mode, runs=runs, steps=n, seed=0)
            for spec in sc.robots:
                mean, above, _ = res.nees_summary(spec.name)
                lo, hi = res.bounds(spec.name)
                keys = [(spec.name, v) for v in spec.variables]
                rc = float(np.mean([res.rmse_central(*k) for k in keys]))
                rt = float(np.mean([res.rmse_truth(*k) for k in keys]))
                tr = float(np.mean([res.trace_ratio(*k) for k in keys if k[1].startswith("T")]))
                table.add_row(
                    mode,
                    f"{runs}×{n}",
                    spec.name,
                    f"{rc:.3g}",
                    f"{rt:.3g}",
                    f"{tr:.2f}",
                    f"{mean:.2f}",
                    f"[{lo:.2f}, {hi:.2f}]",
                    f"{100 * above:.0f}",
                    f"{res.bytes_per_message:.0f}",
                    f"{100 * (1 - res.bytes_per_message / hom):.1f}%",
                )
            table.add_section()
        update(len(MODES))
    console.print(table)
    console.print(
        "RMSE/cent, RMSE/truth: mean over the robot's variables; trP/trPc (T): trace ratio of "
        "its targets at the last step; NEES of the robot's whole state with two-sided 95 % "
        "bounds for M runs (ddf-math §11); saved: bytes against one homogeneous message over "
        f"the team state (N = 26, {hom} bytes)."
    )
    return 0
