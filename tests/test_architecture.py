"""The layering of DESIGN.md section 2, enforced.

- import direction: import-linter contracts in pyproject.toml (estimation is pure,
  drivers import only estimation, nothing imports field);
- only ``field`` (and ``sim_hw/clock.py``, which paces emulated time) reads the wall
  clock, so that everything downstream runs on measurement stamps.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CLOCK_CALLS = {
    ("time", "time"),
    ("time", "time_ns"),
    ("time", "monotonic"),
    ("time", "monotonic_ns"),
    ("time", "perf_counter"),
    ("datetime", "now"),
    ("datetime", "utcnow"),
}
ALLOWED_CLOCK_READERS = {Path("sim_hw/clock.py")}


def test_import_contracts_hold() -> None:
    lint = Path(sys.executable).with_name("lint-imports")
    result = subprocess.run(
        [str(lint), "--config", str(ROOT / "pyproject.toml")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 0, result.stdout + result.stderr


def _clock_reads(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            owner = node.func.value
            name = owner.id if isinstance(owner, ast.Name) else getattr(owner, "attr", "")
            if (name, node.func.attr) in CLOCK_CALLS:
                found.append(f"{path.relative_to(ROOT)}:{node.lineno} {name}.{node.func.attr}()")
    return found


def test_only_field_reads_the_wall_clock() -> None:
    offenders: list[str] = []
    for package in ("estimation", "drivers", "bridge", "sim_hw"):
        for path in sorted((ROOT / package).rglob("*.py")):
            if path.relative_to(ROOT) not in ALLOWED_CLOCK_READERS:
                offenders += _clock_reads(path)
    assert not offenders, "wall-clock reads outside field/: " + ", ".join(offenders)
