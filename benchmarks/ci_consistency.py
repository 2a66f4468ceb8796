"""HS-CI vs full-joint CI consistency study (issue 2 finding 1; ddf-math §7, §11).

For each scenario (anchor tree, 3-robot cycle, 5T_3A chain, 2T_2A) and seed, runs
M = 50 Monte Carlo runs of N = 100 steps of ``hs_ci`` (the paper's rule, with ω = ½ in the
determinant's flat zone: ``estimation.fusion.hs_ci.ci_weight``) and
``ci_full`` (:mod:`estimation.fusion.ci_full`), and of N = 20 steps of
``hs_ci_augmented`` (HS-CI over the common targets' trajectories, whose state grows
every step: :mod:`estimation.fusion.hs_ci`), and reports per robot the mean NEES,
the % of steps whose run-averaged NEES is above / below the 95 % χ² bounds, the same
for the centralized estimator on the same runs, and the worst min eig(P_ddf − P_cent)
of the deterministic covariances: a negative value proves overconfidence, since no
estimator built from a subset of the data has an error covariance below the
centralized (MMSE) one.

    .venv/bin/python benchmarks/ci_consistency.py [--runs 50] [--steps 100] [--seeds 0 1 2 3]
        [--modes hs_ci ci_full hs_ci_augmented]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import _paths  # noqa: F401  (before any project import: see _paths.py)
import numpy as np
from threadpoolctl import threadpool_limits

from estimation.scenarios.definitions import (
    anchor,
    cycle3,
    five_targets_chain,
    two_targets_two_robots,
)
from estimation.scenarios.fleet import AUGMENTED_MODES, Fleet
from estimation.scenarios.montecarlo import run_monte_carlo
from estimation.scenarios.truth import generate_truth
from field.machine import machine

RESULTS = Path(__file__).resolve().parent / "results"
SCENARIOS = (anchor, cycle3, five_targets_chain, two_targets_two_robots)
MODES = ("hs_ci", "ci_full", "hs_ci_augmented")
#: steps of the modes whose state grows every step
AUGMENTED_STEPS = 20


#: a gap below this (relative to the largest covariance entry) counts as negative
GAP_RTOL = 1e-9


def min_eig_gap(scenario, mode: str, steps: int, **options) -> dict[str, tuple[float, int, int]]:
    """Per robot: (min over steps of λ_min(P_ddf − P_cent) over its current variables, the
    step where it occurs, the last step where it is negative or −1). ``options`` go to
    :class:`Fleet` (e.g. ``window``); the covariances do not depend on the data."""
    rng = np.random.default_rng(0)
    truth = generate_truth(scenario, steps, rng)
    fleet = Fleet(scenario, mode, **options)
    worst: dict[str, tuple[float, int, int]] = {}
    for k in range(steps):
        fleet.step(truth, rng)
        for name, node in fleet.nodes.items():
            names = [n for n, _ in node.spec.blocks]
            cov = node.joint.marginal(names).covariance()
            diff = cov - fleet.central.moments(names)[1]
            gap = float(np.linalg.eigvalsh(diff).min())
            low, at, last = worst.get(name, (np.inf, 0, -1))
            if gap < -GAP_RTOL * float(np.abs(cov).max()):
                last = k
            worst[name] = (gap, k, last) if gap < low else (low, at, last)
    return worst


def study(
    runs: int, steps: int, seeds: list[int], modes: tuple[str, ...] = MODES
) -> list[dict[str, object]]:
    rows: list[dict[str, object]] = []
    for make in SCENARIOS:
        sc = make()
        for mode in modes:
            n = min(steps, AUGMENTED_STEPS) if mode in AUGMENTED_MODES else steps
            gaps = min_eig_gap(sc, mode, n)
            for seed in seeds:
                res = run_monte_carlo(sc, mode, runs=runs, steps=n, seed=seed)
                for spec in sc.robots:
                    mean, above, below = res.nees_summary(spec.name)
                    lo, hi = res.bounds(spec.name)
                    avg = res.nees_robot[spec.name].mean(axis=0)
                    cavg = res.nees_central[spec.name].mean(axis=0)
                    rows.append(
                        {
                            "scenario": sc.name,
                            "mode": mode,
                            "seed": seed,
                            "robot": spec.name,
                            "runs": runs,
                            "steps": n,
                            "dim": res.dims[spec.name],
                            "bounds": [lo, hi],
                            "nees_mean": mean,
                            "above_pct": 100 * above,
                            "below_pct": 100 * below,
                            "steps_above": [int(k) for k in np.flatnonzero(avg > hi)],
                            "central_nees_mean": float(cavg.mean()),
                            "central_above_pct": 100 * float(np.mean(cavg > hi)),
                            "min_eig_P_minus_Pcent": gaps[spec.name][0],
                            "min_eig_step": gaps[spec.name][1],
                            "last_negative_step": gaps[spec.name][2],
                            "trace_ratio_final": float(
                                np.mean([res.trace_ratio(spec.name, t) for t in spec.targets])
                            ),
                        }
                    )
                    r = rows[-1]
                    print(
                        f"{sc.name:7s} {mode:15s} seed {seed} {spec.name}: NEES "
                        f"{mean:6.2f} above {r['above_pct']:4.0f}% {r['steps_above']} "
                        f"central above {r['central_above_pct']:3.0f}% gap "
                        f"{r['min_eig_P_minus_Pcent']:+.4f}@{r['min_eig_step']} "
                        f"tr {r['trace_ratio_final']:.2f}",
                        file=sys.stderr,
                        flush=True,
                    )
    return rows


def markdown(rows: list[dict[str, object]], info: dict[str, object]) -> str:
    lines = [
        "# HS-CI, full-joint CI and HS-CI over trajectories: consistency (M runs × N steps "
        "per row)\n",
        f"Machine: {info['cpu']}, {info['cores']} cores, Python {info['python']}, numpy "
        f"{info['numpy']}. Replicas of 10 runs per batch (the seed's random stream depends "
        "on it). `>UB %`: steps whose M-run averaged NEES of the robot's whole state is above "
        "the 95 % two-sided χ² bound; `min eig(P−P_cent)`: worst over the N steps of seed 0 "
        "(negative = provably overconfident). `hs_ci_augmented` keeps every past state of "
        "the common targets, so it runs N = 20 steps only.\n",
        "| scenario | mode | seed | robot | M | N | NEES mean | bounds | >UB % | steps >UB "
        "| <LB % | central >UB % | min eig(P−P_cent) | tr ratio (targets, k=N−1) |",
        "|" + "---|" * 14,
    ]
    for r in rows:
        lo, hi = r["bounds"]  # type: ignore[misc]
        lines.append(
            f"| {r['scenario']} | {r['mode']} | {r['seed']} | {r['robot']} | {r['runs']} "
            f"| {r['steps']} | {r['nees_mean']:.2f} | [{lo:.3f}, {hi:.3f}] "
            f"| {r['above_pct']:.0f} | {r['steps_above']} | {r['below_pct']:.0f} "
            f"| {r['central_above_pct']:.0f} | {r['min_eig_P_minus_Pcent']:+.4f} "
            f"(k={r['min_eig_step']}) | {r['trace_ratio_final']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=50)
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    p.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES))
    args = p.parse_args(argv)
    with threadpool_limits(1):
        rows = study(args.runs, args.steps, args.seeds, tuple(args.modes))
    RESULTS.mkdir(parents=True, exist_ok=True)
    info = machine()
    (RESULTS / "ci_consistency.json").write_text(
        json.dumps({"machine": info, "rows": rows}, indent=1)
    )
    (RESULTS / "ci_consistency.md").write_text(markdown(rows, info))
    return 0


if __name__ == "__main__":
    sys.exit(main())
