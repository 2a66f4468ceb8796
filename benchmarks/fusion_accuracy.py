"""Fusion accuracy benchmark (ddf-math §12 check 16): every mode on every scenario.

Runs 2T_2A, 5T_3A (chain), the 3-robot cycle and the 100-target team for every fusion
mode against the centralized estimator, and writes a JSON list of rows plus a markdown
table with a machine description under benchmarks/results/. Invalid pairs (HS-CF on a
cycle) are skipped and listed as hazards; the augmented modes run N = 20 steps, one run
per state (their state grows by 4 dims per common target per step), the 100-target team
N = 50.

    .venv/bin/python benchmarks/fusion_accuracy.py [--runs M] [--quick] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import _paths  # noqa: F401  (before any project import: see _paths.py)
import numpy as np
from threadpoolctl import threadpool_limits

from estimation.fusion.accounting import homogeneous_bytes, reduction, upper_triangle_floats
from estimation.scenarios.definitions import (
    Scenario,
    cycle3,
    five_targets_chain,
    team,
    two_targets_two_robots,
)
from estimation.scenarios.fleet import AUGMENTED_MODES, CI_MODES, EXACT_AUGMENTED_MODES, MODES
from estimation.scenarios.montecarlo import McResult, run_monte_carlo
from field.machine import machine

RESULTS = Path(__file__).resolve().parent / "results"


def rows_for(sc: Scenario, res: McResult) -> list[dict[str, object]]:
    rows = []
    hom = homogeneous_bytes(sc.team_blocks)
    team_dim = sum(d for _, d in sc.team_blocks)
    for spec in sc.robots:
        mean, above, below = res.nees_summary(spec.name)
        c_mean, c_above, _ = res.nees_summary(spec.name, centralized=True)
        for var, _ in spec.blocks:
            key = (spec.name, var)
            nv = res.nees_var[key].mean(axis=0)
            last10 = [res.trace_ratio(*key, step=k) for k in range(-min(10, res.steps), 0)]
            rows.append(
                {
                    "scenario": sc.name,
                    "mode": res.mode,
                    "robot": spec.name,
                    "variable": var,
                    "runs": res.runs,
                    "steps": res.steps,
                    "rmse_vs_centralized": res.rmse_central(*key),
                    "rmse_vs_truth": res.rmse_truth(*key),
                    "rmse_centralized_vs_truth": float(
                        np.sqrt(np.mean(np.sum(res.err_central_truth[key] ** 2, axis=-1)))
                    ),
                    "trace_ratio": res.trace_ratio(*key),
                    "trace_ratio_last10_max": max(last10),
                    "trace_ratio_last10_mean": float(np.mean(last10)),
                    "nees_mean": float(nv.mean()),
                    "robot_nees_mean": mean,
                    "nees_above_pct": 100.0 * above,
                    "nees_below_pct": 100.0 * below,
                    "centralized_nees_mean": c_mean,
                    "centralized_nees_above_pct": 100.0 * c_above,
                    "bytes_per_message": res.bytes_per_message,
                    "bytes_homogeneous": hom,
                    "bytes_saved_pct": 100.0 * (1.0 - res.bytes_per_message / hom),
                    "payload_saved_pct": 100.0 * reduction(
                        res.payload_floats_per_message, upper_triangle_floats(team_dim)
                    ),
                    "max_info_error_vs_centralized": (
                        res.max_info_error if res.mode in EXACT_AUGMENTED_MODES else None
                    ),
                    "time_per_fusion_step_s": res.seconds_per_step,
                }
            )
    return rows


def run(runs: int, quick: bool) -> tuple[list[dict[str, object]], list[str]]:
    steps = 8 if quick else 100
    scenarios = [two_targets_two_robots(), five_targets_chain(), cycle3(), team()]
    rows: list[dict[str, object]] = []
    hazards: list[str] = []
    with threadpool_limits(1):
        for sc in scenarios:
            for mode in MODES:
                if mode not in CI_MODES and not sc.is_tree():
                    hazards.append(f"{sc.name}/{mode}: cycle, HS-CF double counts (check 11)")
                    continue
                m, k = runs, steps
                if sc.name.startswith("100T"):
                    m, k = (1, 3) if quick else (runs, min(steps, 50))
                # the augmented state grows every step: N = 20, and one run per state
                # (10 replicas in one state cost 3-7x as much: Schur complements grow
                # with the cube of the state)
                if mode in AUGMENTED_MODES:
                    k = min(k, 20)
                one_run = sc.name.startswith("100T") or mode in AUGMENTED_MODES
                t0 = time.perf_counter()
                res = run_monte_carlo(
                    sc,
                    mode,
                    runs=m,
                    steps=k,
                    seed=0,
                    replicas=1 if one_run else 10,
                    timer=time.perf_counter,
                )
                rows.extend(rows_for(sc, res))
                print(
                    f"{sc.name:8s} {mode:20s} M={m:3d} N={k:3d} {time.perf_counter() - t0:6.1f} s",
                    file=sys.stderr,
                )
    return rows, hazards


def summary(rows: list[dict[str, object]]) -> list[str]:
    """One line per (scenario, mode): target trace ratios, worst NEES exceedance, bytes."""
    out = [
        "| scenario | mode | M | N | tr ratio targets (mean / max) "
        "| targets: last 10 steps, mean / worst | tr ratio biases (mean) "
        "| robot NEES mean (min-max) | max >UB % | max <LB % | centralized: max >UB % "
        "| bytes/msg | saved % bytes | saved % payload | max info err |",
        "|" + "---|" * 15,
    ]
    keys = dict.fromkeys((r["scenario"], r["mode"]) for r in rows)
    for sc, mode in keys:
        group = [r for r in rows if (r["scenario"], r["mode"]) == (sc, mode)]
        tt = [float(r["trace_ratio"]) for r in group if str(r["variable"]).startswith("T")]
        tt10 = [float(r["trace_ratio_last10_max"]) for r in group
                if str(r["variable"]).startswith("T")]
        tm10 = [float(r["trace_ratio_last10_mean"]) for r in group
                if str(r["variable"]).startswith("T")]
        tb = [float(r["trace_ratio"]) for r in group if str(r["variable"]).startswith("S")]
        nees_r = [float(r["robot_nees_mean"]) for r in group]
        errs = [
            r["max_info_error_vs_centralized"]
            for r in group
            if r["max_info_error_vs_centralized"] is not None
        ]
        g = group[0]
        out.append(
            f"| {sc} | {mode} | {g['runs']} | {g['steps']} | {np.mean(tt):.3f} / {max(tt):.3f} "
            f"| {np.mean(tm10):.3f} / {max(tt10):.3f} "
            f"| {np.mean(tb):.2f} | {np.mean(nees_r):.2f} ({min(nees_r):.2f}-{max(nees_r):.2f}) "
            f"| {max(float(r['nees_above_pct']) for r in group):.0f} "
            f"| {max(float(r['nees_below_pct']) for r in group):.0f} "
            f"| {max(float(r['centralized_nees_above_pct']) for r in group):.0f} "
            f"| {g['bytes_per_message']:.0f} | {g['bytes_saved_pct']:.2f} "
            f"| {g['payload_saved_pct']:.2f} | {f'{max(errs):.1e}' if errs else ''} |"
        )
    return out


def markdown(rows: list[dict[str, object]], hazards: list[str], info: dict[str, object]) -> str:
    head = (
        "| scenario | mode | robot | var | M | N | RMSE vs cent | RMSE vs truth "
        "| tr ratio | NEES (var) | robot NEES | >UB % | <LB % | cent. NEES | cent. >UB % "
        "| bytes/msg | bytes hom. | saved % (bytes / payload) | max info err | s/step |\n|"
        + ("---|" * 20)
    )
    lines = [
        "# Fusion accuracy (ddf-math §12 check 16)\n",
        f"Machine: {info['cpu']}, {info['cores']} cores, Python {info['python']}, "
        f"numpy {info['numpy']} ({info['platform']}); one BLAS thread.\n",
        "M = Monte Carlo runs, N = steps per run (per row). `tr ratio` = tr P_ddf / tr P_cent "
        "of the variable at the last step (`last 10 steps`: its mean over them, averaged over "
        "the targets, and its maximum over them and the targets; for `hs_cf_window` the "
        "ratio depends on the phase in the window, worst right after its "
        "marginalization); `NEES (var)` the run- and step-averaged NEES of "
        "the variable's marginal; `robot NEES`, `>UB %`, `<LB %` are for the robot's whole "
        "state against the two-sided 95 % χ² bounds for M runs (ddf-math §11); "
        "`centralized` / `cent.` the same for the centralized estimator's marginal over the "
        "robot's variables in the same runs: an exact estimator's M-run average is above the "
        "95 % two-sided bound at 2.5 % of steps on average, and steps are correlated, so one "
        "seed's rate scatters around that (the yardstick for reading `>UB %`). "
        "`max info err` = max |Λ_ddf − Λ_cent| over steps and runs (augmented HS-CF "
        "modes). `hs_cf_augmented` runs one exchange round per step: exact only where every "
        "robot neighbours every other (2T_2A); on the 5T_3A chain the exact mode is "
        "`hs_cf_augmented_diameter` (diameter rounds per step). "
        "Conservative modes (deflated or CI-weighted below the exact filter): "
        "`hs_cf_conservative`, `hs_cf_split`, `hs_cf_window`, `hs_ci`. `ci_full` and "
        "`hs_ci_augmented` are provably consistent (E[NEES] ≤ n) but where they are "
        "near-exact their `>UB %` is an exact filter's chance excursion, read it against "
        "the centralized estimator's in the same runs (`ci_full` is each robot's own filter "
        "on these scenarios: ω = 1 at every exchange, tests/estimation/test_fusion_ci.py). "
        "`s/step` = wall time of one step's exchange (every robot's messages prepared and "
        "fused, CFs updated; not prediction, measurements or the centralized estimator), "
        "for a batch of 10 runs held as replicas in one state (100T_5A and the augmented "
        "modes: one run), from the benchmark's timer.\n",
        "## Summary per scenario and mode\n",
        *summary(rows),
        "\n## Per robot and variable\n",
        head,
    ]
    for r in rows:
        err = r["max_info_error_vs_centralized"]
        lines.append(
            f"| {r['scenario']} | {r['mode']} | {r['robot']} | {r['variable']} "
            f"| {r['runs']} | {r['steps']} "
            f"| {r['rmse_vs_centralized']:.3g} | {r['rmse_vs_truth']:.3g} "
            f"| {r['trace_ratio']:.3f} | {r['nees_mean']:.2f} | {r['robot_nees_mean']:.2f} "
            f"| {r['nees_above_pct']:.0f} | {r['nees_below_pct']:.0f} "
            f"| {r['centralized_nees_mean']:.2f} | {r['centralized_nees_above_pct']:.0f} "
            f"| {r['bytes_per_message']:.0f} | {r['bytes_homogeneous']} "
            f"| {r['bytes_saved_pct']:.2f} / {r['payload_saved_pct']:.2f} "
            f"| {'' if err is None else f'{err:.1e}'} "
            f"| {r['time_per_fusion_step_s']:.3g} |"
        )
    lines.append("\nHazards / skipped:\n" + "\n".join(f"- {h}" for h in hazards))
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=50)
    p.add_argument("--quick", action="store_true", help="small M and N (for tests)")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    return bench(args.runs, args.quick, args.json)


def bench(runs: int, quick: bool, json_path: Path | None) -> int:
    runs = min(runs, 2) if quick else runs
    info = machine()
    rows, hazards = run(runs, quick)
    out = json_path or RESULTS / "fusion_accuracy.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"machine": info, "hazards": hazards, "rows": rows}, indent=1))
    md = out.with_suffix(".md")
    md.write_text(markdown(rows, hazards, info))
    print(f"wrote {out} and {md}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
