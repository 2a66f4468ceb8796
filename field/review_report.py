"""``report.html`` of a run: summary tables, embedded figures, config and summary.json.

The page is self-contained (figures are base64 PNG ``data:`` URIs, the style is inline,
nothing is fetched), so it can be mailed or opened offline next to the log. Tables:

- robots: SLAM horizontal-position RMSE and NEES vs truth, link frames and bytes
  (sent, received, homogeneous equivalent of what was sent), rejected frames, WARN time;
- targets (per robot): position and velocity RMSE vs truth, mean NEES and the share of
  estimates above the one-run 95 % chi-square bound;
- diagnostics per component and raw-frame rates per device.
"""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from field.review import RunLog, load_run, pose_comparison, target_comparison
from field.review_plots import Plot, all_plots

STYLE = """
body { font-family: sans-serif; margin: 1.5em; color: #222; max-width: 1100px; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: right; }
th { background: #eee; } td.text { text-align: left; }
pre { background: #f6f6f6; padding: 0.8em; overflow-x: auto; font-size: 0.85em; }
figure { margin: 1em 0 2em; } figcaption { color: #555; font-size: 0.9em; }
img { max-width: 100%; }
"""


def fmt(value: Any, digits: int = 3) -> str:
    """Numbers for the tables: fixed digits, an em dash for undefined values."""
    if value is None:
        return "—"
    if isinstance(value, int | np.integer):
        return str(int(value))
    value = float(value)
    return "—" if not np.isfinite(value) else f"{value:.{digits}f}"


def robot_rows(log: RunLog) -> list[list[str]]:
    rows = []
    for name, robot in log.robots.items():
        c = pose_comparison(log, name)
        links = robot.links
        out = links.mask("out") if links is not None else None
        inbound = links.mask("in") if links is not None else None
        warn = sum(
            (b - a for h in robot.health.values() for a, b in h.warn_periods(log.duration)), 0.0
        )
        rows.append(
            [
                name,
                fmt(0 if robot.pose is None else len(robot.pose.t)),
                fmt(c.rmse([0, 1]) if c else None),
                fmt(c.mean_nees if c else None, 2),
                fmt(100 * c.fraction_above if c else None, 1),
                fmt(int(out.sum()) if out is not None else 0),
                fmt(int(inbound.sum()) if inbound is not None else 0),
                fmt(int(links.bytes[out].sum()) if links is not None else 0),
                fmt(int(links.bytes[inbound].sum()) if links is not None else 0),
                fmt(int(links.bytes_homogeneous[out].sum()) if links is not None else 0),
                fmt(int(links.rejected.sum()) if links is not None else 0),
                fmt(warn, 1),
            ]
        )
    return rows


ROBOT_HEADER = [
    "robot",
    "poses",
    "pose RMSE xy [m]",
    "pose mean NEES",
    "% above bound",
    "frames out",
    "frames in",
    "bytes out",
    "bytes in",
    "homogeneous bytes out",
    "rejected",
    "WARN time [s]",
]
TARGET_HEADER = [
    "robot",
    "target",
    "estimates",
    "compared",
    "RMSE position [m]",
    "RMSE velocity [m/s]",
    "mean NEES",
    "% above bound",
    "mode",
]


def target_rows(log: RunLog) -> list[list[str]]:
    rows = []
    for name, robot in log.robots.items():
        for tid, track in sorted(robot.targets.items()):
            c = target_comparison(log, name, tid)
            rows.append(
                [
                    name,
                    tid,
                    fmt(len(track.t)),
                    fmt(len(c.t) if c else 0),
                    fmt(c.rmse([0, 2]) if c else None),
                    fmt(c.rmse([1, 3]) if c else None),
                    fmt(c.mean_nees if c else None, 2),
                    fmt(100 * c.fraction_above if c else None, 1),
                    ", ".join(sorted(robot.target_modes.get(tid, ()))) or "—",
                ]
            )
    return rows


def health_rows(log: RunLog) -> list[list[str]]:
    rows = []
    for name, robot in log.robots.items():
        for component, h in sorted(robot.health.items()):
            periods = h.warn_periods(log.duration)
            last = ", ".join(f"{k}={v}" for k, v in h.values[-1].items()) if h.values else ""
            rows.append(
                [
                    name,
                    component,
                    fmt(len(h.t)),
                    fmt(len(periods)),
                    fmt(sum((b - a for a, b in periods), 0.0), 1),
                    h.message[-1],
                    last,
                ]
            )
        for device, stamps in sorted(robot.raw.items()):
            span = float(stamps[-1] - stamps[0]) if len(stamps) > 1 else 0.0
            rate = (len(stamps) - 1) / span if span > 0 else float("nan")
            rows.append([name, f"raw/{device}", fmt(len(stamps)), "", "", f"{fmt(rate, 1)} /s", ""])
    return rows


HEALTH_HEADER = [
    "robot",
    "component / device",
    "messages",
    "WARN periods",
    "WARN time [s]",
    "last message / mean rate",
    "last values",
]


def table(table_id: str, header: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    def cell(text: str, tag: str) -> str:
        numeric = text.replace(".", "", 1).replace("-", "", 1).isdigit() or text == "—"
        cls = "" if numeric or tag == "th" else ' class="text"'
        return f"<{tag}{cls}>{html.escape(text)}</{tag}>"

    head = "".join(cell(h, "th") for h in header)
    body = "".join("<tr>" + "".join(cell(v, "td") for v in row) + "</tr>\n" for row in rows)
    return f'<table id="{table_id}"><thead><tr>{head}</tr></thead>\n<tbody>\n{body}</tbody></table>'


def figure(plot: Plot) -> str:
    data = base64.b64encode(plot.png).decode("ascii")
    return (
        f'<figure id="fig-{plot.name}"><h3>{html.escape(plot.title)}</h3>'
        f'<img alt="{html.escape(plot.title)}" src="data:image/png;base64,{data}">'
        f"<figcaption>{html.escape(plot.caption)}</figcaption></figure>"
    )


def render(
    run_dir: Path, log: RunLog, config: str | None, summary: Any | None, plots: list[Plot]
) -> str:
    total = sum(log.counts.values())
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>field review: {html.escape(run_dir.name)}</title>",
        f"<style>{STYLE}</style></head><body>",
        f"<h1>Run review: {html.escape(str(run_dir))}</h1>",
        f"<p>Log <code>{html.escape(str(log.path))}</code>: {total} messages on "
        f"{len(log.counts)} topics, {fmt(log.duration, 1)} s from log time "
        f"{fmt(log.t0, 3)} s. Robots: {html.escape(', '.join(log.robots) or 'none')}. "
        f"Ground truth: {'yes' if log.truth_poses or log.truth_targets else 'no'}.</p>",
    ]
    if log.notes:
        parts.append("<ul>" + "".join(f"<li>{html.escape(n)}</li>" for n in log.notes) + "</ul>")
    parts += [
        "<h2>Robots</h2>",
        table("robots", ROBOT_HEADER, robot_rows(log)),
        "<h2>Targets</h2>",
        table("targets", TARGET_HEADER, target_rows(log)),
        "<p>NEES ε = eᵀP⁻¹e with e = estimate − truth; bounds are the two-sided 95 % "
        "χ² bounds for one run (M = 1), with n = 2 for robot positions (x, y) and n = 4 for "
        "targets [X, Ẋ, Y, Ẏ]. “—”: no truth or no positive-definite covariance.</p>",
        "<h2>Health</h2>",
        table("health", HEALTH_HEADER, health_rows(log)),
    ]
    if summary is not None:
        parts += [
            "<h2>summary.json</h2>",
            f"<pre>{html.escape(json.dumps(summary, indent=2, sort_keys=True))}</pre>",
        ]
    parts.append("<h2>Figures</h2>")
    parts += [figure(p) for p in plots] or ["<p>Nothing to plot.</p>"]
    if config is not None:
        parts += [
            "<h2>Effective config (config.yaml)</h2>",
            f"<details open><summary>config.yaml</summary><pre>{html.escape(config)}"
            "</pre></details>",
        ]
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def write_report(run_dir: str | Path, out: str | Path | None = None) -> Path:
    """Review ``run_dir`` into ``out`` (default ``<run_dir>/report.html``); the path written."""
    run_dir = Path(run_dir)
    log, config, summary = load_run(run_dir)
    target = Path(out) if out is not None else run_dir / "report.html"
    target.write_text(render(run_dir, log, config, summary, all_plots(log)), encoding="utf-8")
    return target
