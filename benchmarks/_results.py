"""Where a benchmark's results go: ``benchmarks/results/<name>.{json,md}``, the table printed."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / "results"


def publish(name: str, report: dict[str, Any], table: str) -> None:
    """Write ``report`` as ``<name>.json`` and ``table`` as ``<name>.md``; print ``table``."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{name}.json").write_text(json.dumps(report, indent=2))
    (RESULTS / f"{name}.md").write_text(table)
    print(table)
