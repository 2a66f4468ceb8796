"""Conservative filtering policies: uniform λ vs the local/common split at several weights.

Runs the anchor, 2T_2A and 5T_3A scenarios (M = 50, N = 100, seed 1) for
``hs_cf_conservative`` (the authors' one λ, ddf-math §6), ``hs_cf_split`` with
``common_weight`` 1, 3 and 10, ``hs_cf_window`` with windows W = 2, 5 and 10 (split,
weight 1; all in :mod:`estimation.fusion.conservative`), and ``ci_full``,
which on these scenarios fuses nothing (ω* = 1 at every exchange,
tests/estimation/test_fusion_ci.py) and so is each robot's own filter: the no-fusion
baseline that a conservative rule has to beat. Writes JSON rows (the keys of
benchmarks/fusion_accuracy.py plus ``common_weight``, ``window`` and the worst
λ_min(P_ddf − P_cent) of ``ci_consistency.min_eig_gap``) and a markdown summary.

    .venv/bin/python benchmarks/conservative_policies.py [--runs 50] [--steps 100]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import _paths  # noqa: F401  (before any project import: see _paths.py)
from ci_consistency import min_eig_gap
from fusion_accuracy import rows_for, summary
from threadpoolctl import threadpool_limits

from estimation.scenarios.definitions import anchor, five_targets_chain, two_targets_two_robots
from estimation.scenarios.montecarlo import run_monte_carlo
from field.machine import machine

RESULTS = Path(__file__).resolve().parent / "results"
#: (mode, common_weight, window)
VARIANTS: tuple[tuple[str, float, int], ...] = (
    ("hs_cf_conservative", 1.0, 1),
    ("hs_cf_split", 1.0, 1),
    ("hs_cf_split", 3.0, 1),
    ("hs_cf_split", 10.0, 1),
    ("hs_cf_window", 1.0, 2),
    ("hs_cf_window", 1.0, 5),
    ("hs_cf_window", 1.0, 10),
    ("ci_full", 1.0, 1),
)


def _label(mode: str, weight: float, window: int) -> str:
    if mode == "hs_cf_split":
        return f"{mode} w={weight:g}"
    return f"{mode} W={window}" if mode == "hs_cf_window" else mode


def run(runs: int, steps: int, seed: int) -> list[dict[str, object]]:
    rows: list[dict[str, object]] = []
    with threadpool_limits(1):
        for make in (anchor, two_targets_two_robots, five_targets_chain):
            sc = make()
            for mode, weight, window in VARIANTS:
                t0 = time.perf_counter()
                res = run_monte_carlo(sc, mode, runs=runs, steps=steps, seed=seed,  # type: ignore[arg-type]
                                      common_weight=weight, window=window)
                label = _label(mode, weight, window)
                gaps = min_eig_gap(sc, mode, steps, common_weight=weight, window=window)
                for row in rows_for(sc, res):
                    gap, at, last = gaps[str(row["robot"])]
                    rows.append({**row, "mode": label, "common_weight": weight, "window": window,
                                 "min_eig_P_minus_Pcent": gap, "min_eig_step": at,
                                 "last_negative_step": last})
                print(f"{sc.name:8s} {label:20s} {time.perf_counter() - t0:6.1f} s",
                      file=sys.stderr)
    return rows


def markdown(rows: list[dict[str, object]], info: dict[str, object], seed: int) -> str:
    lines = [
        "# Conservative filtering policies (ddf-math §6)\n",
        f"Machine: {info['cpu']}, {info['cores']} cores, Python {info['python']}, "
        f"numpy {info['numpy']}; one BLAS thread. Seed {seed}.\n",
        "`tr ratio` = tr P_ddf / tr P_cent at the last step, targets T and biases S; "
        "NEES columns for each robot's whole state against the two-sided 95 % χ² bounds "
        "(as in fusion_accuracy.md). `ci_full` fuses nothing here (ω* = 1): each robot's "
        "own filter, the no-fusion baseline.\n",
        *summary(rows),
        "\nConservative at every step? The worst λ_min(P_ddf − P_cent) over the robots' "
        "current variables and the steps of one run (the covariances do not depend on the "
        "data), the step where it occurs, and the last step where it is negative (−1: "
        "never): a negative value proves overconfidence at that step.\n",
        "| scenario | mode | min eig (P_ddf − P_cent) | at step | last negative step |",
        "|---|---|---|---|---|",
    ]
    keys = dict.fromkeys((r["scenario"], r["mode"]) for r in rows)
    for sc, mode in keys:
        group = [r for r in rows if (r["scenario"], r["mode"]) == (sc, mode)]
        low = min(group, key=lambda r: float(r["min_eig_P_minus_Pcent"]))
        last = max(int(r["last_negative_step"]) for r in group)
        lines.append(f"| {sc} | {mode} | {float(low['min_eig_P_minus_Pcent']):+.3f} "
                     f"| {low['min_eig_step']} | {last} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=50)
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    info = machine()
    rows = run(args.runs, args.steps, args.seed)
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = args.json or RESULTS / "conservative_policies.json"
    out.write_text(json.dumps({"machine": info, "seed": args.seed, "rows": rows}, indent=1))
    md = out.with_suffix(".md")
    md.write_text(markdown(rows, info, args.seed))
    print(f"wrote {out} and {md}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
