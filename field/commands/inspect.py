"""``field inspect FILE [--json]``: what a recorded capture holds, run through its driver.

The file type is recognised by content first, then by name:

- pcap / pcapng (magic number) -> ``drivers.velodyne.capture.summarize`` (VLP-16);
- ``*.tlog`` -> ``drivers.tlog_capture.summarize`` (MAVLink telemetry log);
- candump log lines ``(stamp) iface ID#DATA`` -> ``drivers.can_capture.summarize``.

Each returns a ``drivers.capture.CaptureSummary``; this command prints its counts
per packet/message type with rates, the decoded measurements, the rejected inputs
with their reasons and the time span, or ``as_dict()`` as JSON with ``--json``.
Exit status 0 on success, 2 if the file is missing or of an unknown type.
"""

from __future__ import annotations

import argparse
import importlib
import json
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from drivers.capture import CaptureSummary

_PCAP_MAGICS = {
    bytes.fromhex("a1b2c3d4"),
    bytes.fromhex("d4c3b2a1"),
    bytes.fromhex("a1b23c4d"),
    bytes.fromhex("4d3cb2a1"),
    bytes.fromhex("0a0d0d0a"),  # pcapng section header block
}
_CANDUMP_LINE = re.compile(rb"^\(\d+(\.\d+)?\)\s+\S+\s+[0-9A-Fa-f]+#")

#: capture kind -> module providing ``summarize(path) -> CaptureSummary``
SUMMARIZERS = {
    "pcap": "drivers.velodyne.capture",
    "tlog": "drivers.tlog_capture",
    "candump": "drivers.can_capture",
}
#: capture kind -> (module, class) of the typed error its driver raises for a bad file
DRIVER_ERRORS = {
    "pcap": ("drivers.velodyne.errors", "VelodyneError"),
    "tlog": ("drivers.autopilot_types", "AutopilotError"),
    "candump": ("drivers.can_capture", "CaptureError"),
}


class UnknownCaptureError(ValueError):
    """The file is not a capture type ``field inspect`` knows."""


def detect_kind(path: Path) -> str:
    """``pcap``, ``tlog`` or ``candump`` from the file's first bytes and its name."""
    with path.open("rb") as f:
        head = f.read(4096)
    if head[:4] in _PCAP_MAGICS:
        return "pcap"
    if path.suffix.lower() == ".tlog":
        return "tlog"
    first_line = head.lstrip().split(b"\n", 1)[0]
    if _CANDUMP_LINE.match(first_line):
        return "candump"
    raise UnknownCaptureError(
        f"{path}: not a pcap/pcapng file, a .tlog or a candump log (first bytes {head[:16]!r})"
    )


def summarize(path: Path) -> CaptureSummary:
    """Run ``path`` through the driver of its kind; driver errors become ours."""
    kind = detect_kind(path)
    module_name = SUMMARIZERS[kind]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as err:
        raise UnknownCaptureError(f"{kind} captures need {module_name}: {err}") from err
    error_module, error_name = DRIVER_ERRORS[kind]
    driver_error = getattr(importlib.import_module(error_module), error_name)
    summarize_file: Callable[[Path], CaptureSummary] = module.summarize
    try:
        return summarize_file(path)
    except driver_error as err:
        raise UnknownCaptureError(f"{path}: the {kind} driver cannot read it: {err}") from err


def _section(
    title: str, counter: dict[str, Any], rates: dict[str, float] | None = None
) -> list[str]:
    if not counter:
        return [f"{title}: none"]
    lines = [f"{title}:"]
    width = max(len(k) for k in counter)
    for name in sorted(counter):
        rate = f"  {rates[name]:10.2f} /s" if rates and name in rates else ""
        lines.append(f"  {name:<{width}}  {counter[name]:>8}{rate}")
    return lines


def format_summary(path: Path, summary: CaptureSummary) -> str:
    lines = [f"{path}: {summary.kind}"]
    if summary.t_start is not None and summary.t_end is not None:
        span = summary.t_end - summary.t_start
        lines.append(f"time span: {summary.t_start:.6f} .. {summary.t_end:.6f} ({span:.3f} s)")
    else:
        lines.append("time span: none (nothing stamped)")
    lines += _section("counts", dict(summary.counts), summary.rates())
    lines += _section("decoded", dict(summary.decoded))
    lines += _section("rejected", dict(summary.rejected))
    for key, value in summary.details.items():
        lines.append(f"{key}: {value}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    path = Path(args.file)
    try:
        if not path.is_file():
            raise UnknownCaptureError(f"{path}: no such file")
        summary = summarize(path)
    except UnknownCaptureError as err:
        print(f"field inspect: {err}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({"file": str(path), **summary.as_dict()}, indent=2, default=str))
    else:
        print(format_summary(path, summary))
    return 0


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="capture file: VLP-16 pcap, MAVLink .tlog or candump .log")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.set_defaults(func=run)
