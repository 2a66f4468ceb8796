"""``field bench [NAME [ARGS...]]``: the project's benchmarks (``benchmarks/NAME.py``).

With no NAME it lists them (each script's first docstring line); ``field bench NAME
ARGS...`` runs ``benchmarks/NAME.py ARGS...`` with this interpreter from the checkout
(each writes ``benchmarks/results/NAME.{json,md}``; ``--help`` shows its options) and
exits with its status. ``fusion`` is ``fusion_accuracy``: DDF modes vs the centralized
estimator (``--runs M``, ``--quick``, ``--json PATH``).
"""

from __future__ import annotations

import argparse
import ast
import subprocess
import sys
from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"
ALIASES = {"fusion": "fusion_accuracy"}


def available() -> dict[str, str]:
    """Benchmark name -> the first line of its docstring (``_*.py`` are helpers)."""
    out = {}
    for script in sorted(BENCHMARKS.glob("[!_]*.py")):
        doc = ast.get_docstring(ast.parse(script.read_text())) or ""
        out[script.stem] = doc.splitlines()[0] if doc else ""
    return out


def run(args: argparse.Namespace) -> int:
    if not BENCHMARKS.is_dir():
        print(f"field bench: no benchmarks at {BENCHMARKS} (they live in the source "
              "checkout, not in an installed wheel)", file=sys.stderr)  # fmt: skip
        return 2
    names = available()
    if args.name is None:
        for name, line in names.items():
            alias = [a for a, target in ALIASES.items() if target == name]
            print(f"{name}{' (' + alias[0] + ')' if alias else ''}: {line}")
        return 0
    name = ALIASES.get(args.name, args.name)
    if name not in names:
        known = ", ".join([*names, *ALIASES])
        print(f"field bench: no benchmark {args.name!r}; one of: {known}", file=sys.stderr)
        return 2
    command = [sys.executable, str(BENCHMARKS / f"{name}.py"), *args.args]
    return subprocess.run(command, cwd=BENCHMARKS.parent, check=False).returncode


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", nargs="?", help="benchmark (none: list them)")
    parser.add_argument(
        "args", nargs=argparse.REMAINDER, help="the benchmark's own options (NAME --help)"
    )
    parser.set_defaults(func=run)
