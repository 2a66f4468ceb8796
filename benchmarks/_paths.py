"""Imported first by every benchmark script: keeps the repository's packages importable.

Run as ``python benchmarks/<name>.py``, a script's own folder comes first on
``sys.path``, so ``benchmarks/drivers.py`` and ``benchmarks/field.py`` (named by the
issues) would shadow the ``drivers`` and ``field`` packages. This moves the
repository root first and the benchmark folder last (benchmark modules stay
importable by each other).
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path[:] = [
    str(HERE.parent),
    *(p for p in sys.path if Path(p or ".").resolve() != HERE),
    str(HERE),
]
