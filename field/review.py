"""A run directory as tidy numpy arrays, and its metrics against ground truth (DESIGN.md §7).

A run directory holds ``config.yaml`` (the effective launch config), ``run.mcap`` (the
run log of :mod:`field.recorder`) and, for emulated runs, ``summary.json``. ``load_run``
reads the log once: estimates, truth, link frames and diagnostics are deserialized;
raw device frames are only counted (their stamps are kept, their bytes are not).

Times are seconds since the first message of the log (``RunLog.t0`` is that stamp).
Metrics follow ddf-math §11-§12: the error is e = x̂ − x with the truth interpolated
linearly at the estimate's stamp (estimates outside the truth's time span are not
compared), ε = eᵀP⁻¹e per sample (``estimation.metrics.nees``; NaN where P is not
positive definite, e.g. the zero covariance of a SLAM engine that reports none), and
for one run (M = 1) the two-sided 95 % chi-square bounds of ``chi2_bounds(1, n)``.
"""

from __future__ import annotations

import json
import re
import struct
import tempfile
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader

from estimation.gaussian import FloatArray
from estimation.metrics import chi2_bounds, nees, rmse
from field.recorder import read_log
from field.review_recover import recover

#: LinkFrame statuses that mean the receiver refused the frame (field/links.py reasons)
REJECTED_STATUSES = frozenset(
    {"rejected", "malformed", "misrouted", "stale_ack", "stale_epoch", "replayed", "invalid"}
)
CONFIDENCE = 0.95


#: topics the review reads, besides ``/<robot>/raw/<device>`` (field/recorder.py)
REVIEWED_TOPIC = re.compile(
    r"^/(truth/targets|truth/[^/]+/odometry|[^/]+/(slam/odometry|targets|links|diagnostics))$"
)


class ReviewError(ValueError):
    """A run cannot be reviewed: which path, and what is missing or unreadable."""


def is_rejected(status: str) -> bool:
    return status in REJECTED_STATUSES or status.startswith("rejected")


@dataclass(frozen=True)
class Track:
    """One estimate stream: stamps ``t`` [N], values ``x`` [N, d], covariances ``P`` [N, d, d]."""

    t: FloatArray
    x: FloatArray
    P: FloatArray | None = None


@dataclass(frozen=True)
class Links:
    """Link frames of one robot, one entry per frame (``field.log_types`` LinkFrame)."""

    t: FloatArray
    peer: np.ndarray
    direction: np.ndarray
    kind: np.ndarray
    status: np.ndarray
    bytes: np.ndarray
    bytes_homogeneous: np.ndarray

    def mask(self, direction: str) -> np.ndarray:
        return self.direction == direction

    @property
    def rejected(self) -> np.ndarray:
        return np.array([is_rejected(str(s)) for s in self.status], dtype=bool)


@dataclass(frozen=True)
class Health:
    """One component's diagnostics: stamps, levels (0 OK, 1 WARN, 2 ERROR), messages, values."""

    t: FloatArray
    level: np.ndarray
    message: list[str]
    values: list[dict[str, str]]

    def warn_periods(self, t_end: float) -> list[tuple[float, float]]:
        """Intervals from a non-OK status to the next OK one (or ``t_end``)."""
        periods: list[tuple[float, float]] = []
        start: float | None = None
        for t, level in zip(self.t, self.level, strict=True):
            if level > 0 and start is None:
                start = float(t)
            elif level == 0 and start is not None:
                periods.append((start, float(t)))
                start = None
        if start is not None:
            periods.append((start, t_end))
        return periods


@dataclass
class RobotLog:
    name: str
    pose: Track | None = None
    targets: dict[str, Track] = field(default_factory=dict)
    target_modes: dict[str, set[str]] = field(default_factory=dict)
    links: Links | None = None
    health: dict[str, Health] = field(default_factory=dict)
    raw: dict[str, FloatArray] = field(default_factory=dict)


@dataclass
class RunLog:
    path: Path
    t0: float
    duration: float
    robots: dict[str, RobotLog]
    truth_poses: dict[str, Track]
    truth_targets: dict[str, Track]
    counts: dict[str, int]
    notes: list[str]


# ---------------------------------------------------------------------------- loading
MCAP_MAGIC = b"\x89MCAP0\r\n"


class TruncatedLogError(ReviewError):
    """The log starts as MCAP but has no readable summary: the run did not finish it."""


def _topics(path: Path) -> dict[str, int]:
    """Topic -> message count, from the log's summary section."""
    magic = b""
    try:
        with path.open("rb") as f:
            magic = f.read(len(MCAP_MAGIC))
            f.seek(0)
            summary = make_reader(f).get_summary()
    except (McapError, OSError, struct.error) as err:
        error = TruncatedLogError if magic == MCAP_MAGIC else ReviewError
        raise error(f"{path}: unreadable run log ({type(err).__name__}: {err})") from err
    if summary is None or summary.statistics is None:
        raise TruncatedLogError(f"{path}: the run log has no summary section")
    counts = summary.statistics.channel_message_counts
    return {c.topic: counts.get(cid, 0) for cid, c in summary.channels.items()}


def _raw_stamps(path: Path, topics: list[str]) -> dict[str, FloatArray]:
    """Log times of raw frames per topic, without deserializing their bytes."""
    stamps: dict[str, list[float]] = defaultdict(list)
    with path.open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=topics):
            stamps[channel.topic].append(message.log_time * 1e-9)
    return {k: np.asarray(v) for k, v in stamps.items()}


class _Columns:
    """Accumulates per-stream rows, then stacks them into arrays."""

    def __init__(self) -> None:
        self.rows: dict[tuple[str, ...], list[tuple[Any, ...]]] = defaultdict(list)

    def add(self, key: tuple[str, ...], *row: Any) -> None:
        self.rows[key].append(row)

    def tracks(self, with_cov: bool) -> dict[tuple[str, ...], Track]:
        out = {}
        for key, rows in self.rows.items():
            t, x, P = zip(*rows, strict=True)
            out[key] = Track(np.asarray(t), np.asarray(x), np.asarray(P) if with_cov else None)
        return out


def _odometry_row(m: Any) -> tuple[FloatArray, FloatArray]:
    p = m.pose.pose.position
    cov = np.asarray(m.pose.covariance, dtype=np.float64).reshape(6, 6)
    return np.array([p.x, p.y, p.z]), cov[:2, :2]


def load_run(run_dir: str | Path) -> tuple[RunLog, str | None, Any | None]:
    """The run's log, its config text (None if absent) and its summary.json (None if absent)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ReviewError(f"{run_dir}: not a run directory (no such directory)")
    log_path = run_dir / "run.mcap"
    if not log_path.is_file():
        raise ReviewError(
            f"{run_dir}: not a run directory: run.mcap is missing "
            "(a run directory holds config.yaml, run.mcap and, if emulated, summary.json)"
        )
    config_path, summary_path = run_dir / "config.yaml", run_dir / "summary.json"
    config = config_path.read_text() if config_path.is_file() else None
    summary = None
    if summary_path.is_file():
        try:
            summary = json.loads(summary_path.read_text())
        except json.JSONDecodeError as err:
            raise ReviewError(f"{summary_path}: not valid JSON ({err})") from err
    log = load_log(log_path)
    if config is None:
        log.notes.append(f"{config_path} is missing: the effective config is not shown")
    return log, config, summary


def load_log(path: Path) -> RunLog:
    """Read ``run.mcap`` into a :class:`RunLog`; unreadable logs raise :class:`ReviewError`.

    A truncated log (the run crashed) is reviewed from the messages before the cut
    (:func:`field.review_recover.recover`), with a note saying so.
    """
    try:
        return _load(path, path, _topics(path), [])
    except TruncatedLogError as err:
        with tempfile.TemporaryDirectory(prefix="field-review-") as tmp:
            copy = Path(tmp) / "recovered.mcap"
            count = recover(path, copy)
            if count == 0:
                raise ReviewError(f"{err}; no complete message before the cut") from err
            note = (
                f"{path} is truncated (the run did not finish its log): "
                f"reviewing the {count} complete messages before the cut"
            )
            return _load(copy, path, _topics(copy), [note])


def _load(path: Path, shown: Path, counts: dict[str, int], notes: list[str]) -> RunLog:
    raw_topics = sorted(t for t in counts if "/raw/" in t)
    robots: dict[str, RobotLog] = {}
    poses, targets, truth_p, truth_t = _Columns(), _Columns(), _Columns(), _Columns()
    links: dict[str, list[tuple[Any, ...]]] = defaultdict(list)
    health: dict[tuple[str, str], list[tuple[Any, ...]]] = defaultdict(list)

    def robot(name: str) -> RobotLog:
        return robots.setdefault(name, RobotLog(name))

    def on_message(topic: str, t: float, m: Any) -> None:
        parts = topic.strip("/").split("/")
        if parts[0] == "truth":
            if parts[1:] == ["targets"]:
                truth_t.add((m.target_id,), t, np.asarray(m.state), 0.0)
            elif len(parts) == 3 and parts[2] == "odometry":
                xyz, _ = _odometry_row(m)
                truth_p.add((parts[1],), t, xyz, 0.0)
            return
        name, rest = parts[0], "/".join(parts[1:])
        robot(name)
        if rest == "slam/odometry":
            poses.add((name,), t, *_odometry_row(m))
        elif rest == "targets":
            robots[name].target_modes.setdefault(m.target_id, set()).add(m.mode)
            targets.add(
                (name, m.target_id), t, np.asarray(m.state), np.asarray(m.covariance).reshape(4, 4)
            )
        elif rest == "links":
            links[name].append(
                (t, m.peer, m.direction, m.kind, m.status, m.bytes, m.bytes_homogeneous)
            )
        elif rest == "diagnostics":
            for s in m.status:
                component = s.name.split("/", 1)[-1]
                values = {kv.key: kv.value for kv in s.values}
                health[(name, component)].append((t, int(s.level), s.message, values))

    known = [t for t in counts if REVIEWED_TOPIC.match(t)]
    for topic in sorted(set(counts) - set(known) - set(raw_topics)):
        notes.append(f"topic {topic} ({counts[topic]} messages) is not part of this review")
    t_first, t_last = np.inf, -np.inf
    try:
        for msg in read_log(path, set(known)) if known else ():
            t_first, t_last = min(t_first, msg.log_time), max(t_last, msg.log_time)
            on_message(msg.topic, msg.log_time, msg.message)
        raw = _raw_stamps(path, raw_topics) if raw_topics else {}
    except (McapError, OSError, ValueError, KeyError, IndexError, struct.error) as err:
        raise ReviewError(f"{shown}: unreadable run log ({type(err).__name__}: {err})") from err
    for stamps in raw.values():
        if stamps.size:
            t_first, t_last = min(t_first, stamps[0]), max(t_last, stamps[-1])
    if not np.isfinite(t_first):
        raise ReviewError(f"{shown}: the run log holds no messages")
    t0 = float(t_first)

    def shifted(tr: Track) -> Track:
        return Track(tr.t - t0, tr.x, tr.P)

    for (name,), tr in poses.tracks(with_cov=True).items():
        robots[name].pose = shifted(tr)
    for (name, tid), tr in targets.tracks(with_cov=True).items():
        robots[name].targets[tid] = shifted(tr)
    for name, rows in links.items():
        columns = (np.asarray(c) for c in zip(*rows, strict=True))
        t, peer, direction, kind, status, nbytes, homog = columns
        robots[name].links = Links(
            t - t0, peer, direction, kind, status, nbytes.astype(np.int64), homog.astype(np.int64)
        )
    for (name, component), rows in health.items():
        t, level, message, values = zip(*rows, strict=True)
        robots[name].health[component] = Health(
            np.asarray(t) - t0, np.asarray(level), list(message), list(values)
        )
    for topic, stamps in raw.items():
        name, _, device = topic.strip("/").split("/", 2)
        robot(name).raw[device] = stamps - t0
    return RunLog(
        path=shown,
        t0=t0,
        duration=float(t_last - t_first),
        robots=dict(sorted(robots.items())),
        truth_poses={k[0]: shifted(v) for k, v in sorted(truth_p.tracks(False).items())},
        truth_targets={k[0]: shifted(v) for k, v in sorted(truth_t.tracks(False).items())},
        counts=counts,
        notes=notes,
    )


# ---------------------------------------------------------------------------- metrics
@dataclass(frozen=True)
class Comparison:
    """An estimate stream against truth at the estimate's stamps (inside the truth's span)."""

    t: FloatArray
    error: FloatArray  # [N, d]: estimate − truth
    nees: FloatArray  # [N]; NaN where P is not positive definite
    dim: int

    @property
    def bounds(self) -> tuple[float, float]:
        return chi2_bounds(1, self.dim, CONFIDENCE)

    def rmse(self, columns: list[int]) -> float:
        return float(rmse(self.error[:, columns])) if len(self.t) else float("nan")

    @property
    def mean_nees(self) -> float:
        valid = self.nees[np.isfinite(self.nees)]
        return float(valid.mean()) if valid.size else float("nan")

    @property
    def fraction_above(self) -> float:
        """Fraction of samples with a defined NEES above the upper bound (M = 1)."""
        valid = self.nees[np.isfinite(self.nees)]
        return float(np.mean(valid > self.bounds[1])) if valid.size else float("nan")


def _nees_or_nan(error: FloatArray, P: FloatArray) -> FloatArray:
    out = np.full(len(error), np.nan)
    finite = np.all(np.isfinite(P), axis=(1, 2))
    ok = np.zeros(len(error), dtype=bool)
    if finite.any():
        sym = 0.5 * (P[finite] + np.swapaxes(P[finite], 1, 2))
        ok[finite] = np.linalg.eigvalsh(sym)[:, 0] > 0.0
    if ok.any():
        out[ok] = nees(error[ok], np.linalg.inv(P[ok]))
    return out


def compare(estimate: Track, truth: Track, columns: list[int] | None = None) -> Comparison:
    """Errors and NEES of ``estimate`` against ``truth`` (its ``columns``, all if None)."""
    truth_x = truth.x if columns is None else truth.x[:, columns]
    inside = (estimate.t >= truth.t[0]) & (estimate.t <= truth.t[-1])
    t = estimate.t[inside]
    ref = np.column_stack([np.interp(t, truth.t, truth_x[:, j]) for j in range(truth_x.shape[1])])
    error = estimate.x[inside] - ref
    if estimate.P is None:
        values = np.full(len(t), np.nan)
    else:
        values = _nees_or_nan(error, estimate.P[inside])
    return Comparison(t, error, values, error.shape[1])


def pose_comparison(log: RunLog, name: str) -> Comparison | None:
    """Horizontal (x, y) SLAM position against the robot's true position."""
    pose, truth = log.robots[name].pose, log.truth_poses.get(name)
    if pose is None or truth is None or len(truth.t) == 0:
        return None
    return compare(Track(pose.t, pose.x[:, :2], pose.P), truth, columns=[0, 1])


def target_comparison(log: RunLog, name: str, target_id: str) -> Comparison | None:
    """A robot's [X, Xdot, Y, Ydot] estimate of a target against its true state."""
    truth = log.truth_targets.get(target_id)
    if truth is None or len(truth.t) == 0:
        return None
    return compare(log.robots[name].targets[target_id], truth)
