"""Which code and which numeric libraries wrote a run, so a replay can say they changed.

``field run`` and ``field sim`` record :func:`code_identity` in every robot's run log
(MCAP metadata ``code``). ``field replay`` compares it with its own: a replay is exact
only on the code that recorded the run, and when it differs, the first question is
whether the log or the code changed (a fusion rule's weight, a SLAM default, a GTSAM
release). The identity is:

- ``sources``: the first 16 hex digits of a SHA-256 over every ``.py`` file of the
  project's packages (relative path and bytes, in sorted order), so it needs no git
  checkout and tells an edited installation from a released one;
- ``fieldstack`` and the numeric libraries' versions (numpy, scipy, gtsam), from the
  installed distributions' metadata.
"""

from __future__ import annotations

import functools
import hashlib
from collections.abc import Mapping, Sequence
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

#: the project's top-level packages (pyproject.toml), whose sources are fingerprinted
PACKAGES = ("estimation", "field", "drivers", "bridge", "sim_hw")
#: distributions whose version can change an estimate
DISTRIBUTIONS = ("fieldstack", "numpy", "scipy", "gtsam")
#: where the packages live (this file is field/code_identity.py)
ROOT = Path(__file__).resolve().parent.parent


def source_fingerprint(root: Path, packages: Sequence[str]) -> str:
    """SHA-256 (16 hex digits) over the ``.py`` files of ``packages`` under ``root``."""
    digest = hashlib.sha256()
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            digest.update(path.relative_to(root).as_posix().encode())
            digest.update(b"\0")
            digest.update(path.read_bytes())
            digest.update(b"\0")
    return digest.hexdigest()[:16]


def _version(distribution: str) -> str:
    try:
        return version(distribution)
    except PackageNotFoundError:
        return "not installed"


@functools.cache
def code_identity() -> dict[str, str]:
    """This process's code: ``sources`` plus one version per :data:`DISTRIBUTIONS`."""
    identity = {"sources": source_fingerprint(ROOT, PACKAGES)}
    identity.update({name: _version(name) for name in DISTRIBUTIONS})
    return identity


def code_differences(recorded: Mapping[str, str] | None, current: Mapping[str, str]) -> list[str]:
    """What differs between the code that wrote a run (``recorded``) and ``current``,
    one phrase per item; empty when they are the same."""
    if recorded is None:
        return ["the run log does not record the code that wrote it (it predates that record)"]
    changes = []
    for key, now in current.items():
        then = recorded.get(key, "not recorded")
        if then != now:
            what = "the project's source files" if key == "sources" else key
            changes.append(f"{what}: {then} at the run, {now} now")
    return changes
