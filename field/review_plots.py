"""Figures of a run review (``field review``), rendered with matplotlib's Agg canvas to PNG.

Each function takes a :class:`field.review.RunLog` and returns a :class:`Plot` (title,
caption, PNG bytes) or None when the log holds nothing it could show. Figures are built
on ``matplotlib.figure.Figure`` directly (no pyplot state), so reviews can run in
threads and never open a window. Time axes are seconds since the log's first message.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse

from estimation.gaussian import FloatArray
from field.review import CONFIDENCE, RunLog, pose_comparison, target_comparison

ELLIPSES_PER_TRACK = 8
SIGMA = 2.0
TIME_LABEL = "time since run start [s]"


@dataclass(frozen=True)
class Plot:
    name: str
    title: str
    caption: str
    png: bytes


def per_second(
    stamps: FloatArray, duration: float, weights: FloatArray | None = None
) -> tuple[FloatArray, FloatArray]:
    """Counts (or sums of ``weights``) in 1 s bins: bin starts and values per second."""
    edges = np.arange(0.0, max(duration, 0.0) + 1.0 + 1e-9, 1.0)
    values, _ = np.histogram(stamps, bins=edges, weights=weights)
    return edges[:-1], values.astype(np.float64)


def _png(fig: Figure) -> bytes:
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, metadata={"Software": None})
    return buf.getvalue()


def _grid(rows: int, cols: int = 1, height: float = 3.2, **kw: object) -> tuple[Figure, list]:
    fig = Figure(figsize=(10, max(height * rows, 3.0)), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False, **kw)
    return fig, [ax for row in axes for ax in row]


def covariance_ellipse(mean: np.ndarray, cov: np.ndarray, sigma: float = SIGMA) -> Ellipse | None:
    """The ``sigma`` contour of a 2x2 covariance, or None if it is not positive definite."""
    if not np.all(np.isfinite(cov)):
        return None
    values, vectors = np.linalg.eigh(0.5 * (cov + cov.T))
    if values[0] <= 0.0:
        return None
    angle = float(np.degrees(np.arctan2(vectors[1, 1], vectors[0, 1])))
    width, height = 2.0 * sigma * np.sqrt(values[1]), 2.0 * sigma * np.sqrt(values[0])
    return Ellipse(tuple(mean), width, height, angle=angle, fill=False, lw=0.8)


def trajectories(log: RunLog) -> Plot | None:
    """One panel per robot: SLAM path vs true path, its target tracks with 2σ ellipses."""
    names = [n for n, r in log.robots.items() if r.pose is not None or r.targets]
    if not names:
        return None
    fig, axes = _grid(len(names), height=5.0)
    for ax, name in zip(axes, names, strict=True):
        robot = log.robots[name]
        if robot.pose is not None:
            ax.plot(robot.pose.x[:, 0], robot.pose.x[:, 1], "-", lw=1.5, label=f"{name} SLAM")
        if name in log.truth_poses:
            xy = log.truth_poses[name].x
            ax.plot(xy[:, 0], xy[:, 1], "k--", lw=1.0, label=f"{name} truth")
        for tid, track in robot.targets.items():
            (line,) = ax.plot(track.x[:, 0], track.x[:, 2], "-", lw=1.2, label=f"{tid} estimate")
            step = max(1, len(track.t) // ELLIPSES_PER_TRACK)
            for i in range(0, len(track.t), step):
                assert track.P is not None
                cov = track.P[i][np.ix_([0, 2], [0, 2])]
                ellipse = covariance_ellipse(track.x[i, [0, 2]], cov)
                if ellipse is not None:
                    ellipse.set_edgecolor(line.get_color())
                    ax.add_patch(ellipse)
            if tid in log.truth_targets:
                truth = log.truth_targets[tid].x
                ax.plot(
                    truth[:, 0],
                    truth[:, 2],
                    ":",
                    color=line.get_color(),
                    lw=1.5,
                    label=f"{tid} truth",
                )
        ax.set_title(f"{name}: SLAM trajectory and target tracks ({SIGMA:.0f}σ ellipses)")
        ax.set_xlabel("x (east) [m]")
        ax.set_ylabel("y (north) [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize="small")
    return Plot(
        "trajectories",
        "Trajectories and target tracks",
        "Solid: estimates; dashed/dotted: ground truth; ellipses: "
        f"{SIGMA:.0f}σ position covariance at about {ELLIPSES_PER_TRACK} stamps per track.",
        _png(fig),
    )


def errors(log: RunLog) -> Plot | None:
    """Horizontal position error norms vs truth over time: robots, then targets."""
    robots = {n: c for n in log.robots if (c := pose_comparison(log, n)) is not None}
    targets = {
        (n, tid): c
        for n, r in log.robots.items()
        for tid in r.targets
        if (c := target_comparison(log, n, tid)) is not None
    }
    if not robots and not targets:
        return None
    fig, axes = _grid(2, sharex=True)
    for name, c in robots.items():
        axes[0].plot(c.t, np.linalg.norm(c.error, axis=1), lw=1.0, label=name)
    for (name, tid), c in targets.items():
        axes[1].plot(
            c.t, np.linalg.norm(c.error[:, [0, 2]], axis=1), lw=1.0, label=f"{name}: {tid}"
        )
    axes[0].set_title("robot position error (SLAM − truth), horizontal")
    axes[1].set_title("target position error (estimate − truth)")
    for ax in axes:
        ax.set_ylabel("error norm [m]")
        ax.grid(True, alpha=0.3)
        if ax.lines:
            ax.legend(loc="upper left", fontsize="small", ncols=4)
    axes[1].set_xlabel(TIME_LABEL)
    return Plot(
        "errors",
        "Position errors vs truth",
        "‖x̂ − x‖ over (x, y), truth interpolated at the estimate stamps.",
        _png(fig),
    )


def nees_plot(log: RunLog) -> Plot | None:
    """Target NEES over time per robot, with the one-run χ²(4) bounds."""
    panels = []
    for name, robot in log.robots.items():
        comps = {
            tid: c
            for tid in robot.targets
            if (c := target_comparison(log, name, tid)) is not None and np.isfinite(c.nees).any()
        }
        if comps:
            panels.append((name, comps))
    if not panels:
        return None
    fig, axes = _grid(len(panels), sharex=True)
    for ax, (name, comps) in zip(axes, panels, strict=True):
        for tid, c in comps.items():
            ax.plot(c.t, c.nees, ".-", ms=2, lw=0.6, label=tid)
        lo, hi = next(iter(comps.values())).bounds
        for value, text in ((lo, "lower"), (hi, "upper")):
            ax.axhline(
                value,
                color="r",
                ls="--",
                lw=1.0,
                label=f"{CONFIDENCE:.0%} {text} bound ({value:.2f})",
            )
        ax.axhline(4.0, color="gray", ls=":", lw=1.0, label="expected (n = 4)")
        ax.set_yscale("log")
        ax.set_ylabel("NEES ε = eᵀP⁻¹e [-]")
        ax.set_title(f"{name}: target NEES, one run (M = 1, n = 4)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize="small")
    axes[-1].set_xlabel(TIME_LABEL)
    return Plot(
        "nees",
        "Target NEES",
        "ε per estimate; a consistent estimator stays inside the bounds about 95 % of the time.",
        _png(fig),
    )


def link_bytes(log: RunLog) -> Plot | None:
    """Per robot: cumulative and per-second bytes on its links vs the homogeneous equivalent."""
    names = [n for n, r in log.robots.items() if r.links is not None and len(r.links.t)]
    if not names:
        return None
    fig, axes = _grid(len(names), 2, height=3.0)
    for i, name in enumerate(names):
        links = log.robots[name].links
        assert links is not None
        cum, rate = axes[2 * i], axes[2 * i + 1]
        for direction, style in (("out", "-"), ("in", "-.")):
            sel = links.mask(direction)
            if not sel.any():
                continue
            t = links.t[sel]
            for series, what, ls in (
                (links.bytes[sel], "", style),
                (links.bytes_homogeneous[sel], " homogeneous", ":"),
            ):
                label = f"{direction}{what}"
                cum.step(t, np.cumsum(series) / 1e3, where="post", ls=ls, label=label)
                bins, values = per_second(t, log.duration, series.astype(np.float64))
                rate.step(bins, values / 1e3, where="post", ls=ls, label=label)
        total, homogeneous = links.bytes.sum(), links.bytes_homogeneous.sum()
        share = f", {100 * total / homogeneous:.1f} % of homogeneous" if homogeneous else ""
        cum.set_title(f"{name}: cumulative link bytes (in + out {total / 1e3:.1f} kB{share})")
        cum.set_ylabel("kB")
        rate.set_title(f"{name}: link bytes per second")
        rate.set_ylabel("kB/s")
        for ax in (cum, rate):
            ax.set_xlabel(TIME_LABEL)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize="small")
    return Plot(
        "links",
        "Link traffic",
        "Encoded fusion-frame bytes sent (out) and received "
        "(in), against what a homogeneous (full-state) exchange would have sent.",
        _png(fig),
    )


def _status_timeline(ax: Axes, log: RunLog, name: str) -> None:
    components = log.robots[name].health
    colors = {0: "tab:green", 1: "tab:orange", 2: "tab:red"}
    for row, component in enumerate(sorted(components)):
        h = components[component]
        ends = np.append(h.t[1:], log.duration)
        spans = [(float(a), float(b - a)) for a, b in zip(h.t, ends, strict=True)]
        ax.broken_barh(
            spans, (row - 0.4, 0.8), facecolors=[colors.get(int(lv), "tab:red") for lv in h.level]
        )
    ax.set_yticks(range(len(components)), sorted(components))
    ax.set_ylim(-0.6, max(len(components), 1) - 0.4)
    ax.set_xlabel(TIME_LABEL)
    ax.set_title(f"{name}: component status (green OK, orange WARN, red ERROR)")


def health(log: RunLog) -> Plot | None:
    """Per robot: raw frame rates per device with WARN periods shaded, and a status timeline."""
    names = [n for n, r in log.robots.items() if r.raw or r.health]
    if not names:
        return None
    fig = Figure(figsize=(10, 4.6 * len(names)), layout="constrained")
    axes = fig.subplots(
        2 * len(names), 1, sharex=True, gridspec_kw={"height_ratios": [3, 1.3] * len(names)}
    )
    for i, name in enumerate(names):
        robot = log.robots[name]
        rates, timeline = axes[2 * i], axes[2 * i + 1]
        for device, stamps in sorted(robot.raw.items()):
            bins, counts = per_second(stamps, log.duration)
            rates.step(bins, counts, where="post", label=device)
        first = True
        for h in robot.health.values():
            for start, end in h.warn_periods(log.duration):
                rates.axvspan(
                    start,
                    end,
                    color="tab:orange",
                    alpha=0.2,
                    label="WARN period" if first else None,
                )
                first = False
        rates.set_title(f"{name}: raw frames per second by device")
        rates.set_ylabel("frames/s")
        rates.grid(True, alpha=0.3)
        if rates.get_legend_handles_labels()[0]:
            rates.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize="small")
        _status_timeline(timeline, log, name)
    return Plot(
        "health",
        "Driver health",
        "Receive rates from the raw-frame log (1 s bins); "
        "shaded: periods when a component reported WARN or worse.",
        _png(fig),
    )


ALL = (trajectories, errors, nees_plot, link_bytes, health)


def all_plots(log: RunLog) -> list[Plot]:
    return [p for make in ALL if (p := make(log)) is not None]
