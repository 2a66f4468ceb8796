"""``field demo``: fusion Monte Carlo on the 5T_3A chain, every mode vs centralized.

Prints, per mode and robot, the RMSE against the centralized estimate and against
truth, the trace ratio, the NEES with its χ² bounds, and the bytes saved against
homogeneous fusion (ddf-math §10-§12).
"""

from __future__ import annotations

import argparse

import numpy as np
from rich.console import Console
from rich.table import Table
from threadpoolctl import threadpool_limits

from estimation.fusion.accounting import homogeneous_bytes
from estimation.scenarios.definitions import five_targets_chain
from estimation.scenarios.fleet import MODES
from estimation.scenarios.montecarlo import run_monte_carlo


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--runs", type=int, default=20, help="Monte Carlo runs M")
    parser.add_argument("--steps", type=int, default=60, help="steps per run")
    parser.set_defaults(func=_demo)


def _demo(args: argparse.Namespace) -> int:
    sc = five_targets_chain()
    console = Console()
    table = Table(title=f"{sc.name} chain, M={args.runs}, N={args.steps}: DDF vs centralized")
    for col in ("mode", "robot", "RMSE vs cent", "RMSE vs truth", "tr ratio (T)",
                "NEES", "bounds", "> UB %", "bytes/msg", "saved"):
        table.add_column(col, justify="right")
    hom = homogeneous_bytes(sc.team_blocks)
    with threadpool_limits(1):
        for mode in MODES:
            steps = min(args.steps, 20) if mode == "hs_cf_augmented" else args.steps
            runs = min(args.runs, 5) if mode == "hs_cf_augmented" else args.runs
            res = run_monte_carlo(sc, mode, runs=runs, steps=steps, seed=0)
            for spec in sc.robots:
                mean, above, _ = res.nees_summary(spec.name)
                lo, hi = res.bounds(spec.name)
                keys = [(spec.name, v) for v in spec.variables]
                rc = float(np.mean([res.rmse_central(*k) for k in keys]))
                rt = float(np.mean([res.rmse_truth(*k) for k in keys]))
                tr = float(np.mean([res.trace_ratio(*k) for k in keys if k[1].startswith("T")]))
                table.add_row(mode, spec.name, f"{rc:.3g}", f"{rt:.3g}", f"{tr:.2f}",
                              f"{mean:.2f}", f"[{lo:.2f}, {hi:.2f}]", f"{100 * above:.0f}",
                              f"{res.bytes_per_message:.0f}",
                              f"{100 * (1 - res.bytes_per_message / hom):.1f}%")
    console.print(table)
    console.print(f"homogeneous message: {hom} bytes (N = 26 → 377 doubles)")
    return 0
