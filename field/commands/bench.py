"""``field bench fusion``: the fusion accuracy benchmark (benchmarks/fusion_accuracy.py)."""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "fusion_accuracy.py"


def _load_bench():  # benchmarks/ is a script directory, not a package
    if str(BENCH.parent) not in sys.path:
        sys.path.append(str(BENCH.parent))  # for its ``import _paths`` (see benchmarks/)
    spec = importlib.util.spec_from_file_location("fusion_accuracy", BENCH)
    if spec is None or spec.loader is None:
        raise FileNotFoundError(BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def register(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="bench", metavar="BENCH", required=True)
    fusion = sub.add_parser("fusion", help="DDF modes vs the centralized estimator")
    fusion.add_argument("--runs", type=int, default=50, help="Monte Carlo runs M")
    fusion.add_argument("--quick", action="store_true", help="small M and N")
    fusion.add_argument("--json", type=Path, default=None, help="output JSON path")
    fusion.set_defaults(func=_fusion)


def _fusion(args: argparse.Namespace) -> int:
    return int(_load_bench().bench(args.runs, args.quick, args.json))
