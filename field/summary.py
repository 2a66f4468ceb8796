"""The summary of an emulated fleet run, and its fleet log.

Per robot and target: RMSE of the position estimate against truth, mean NEES
(ε = eᵀP⁻¹e over the 4-D state, truth interpolated at the estimate's stamp) and
the number of estimates; per link (from the sender's log): bytes sent, the
homogeneous equivalent (the sender's whole state, N(N+3)/2 doubles per message,
ddf-math §10), messages and rejections; with the centralized reference, each
target's RMSE against it and (``centralized``) the reference's own RMSE vs truth. The
fleet log ``run.mcap`` gathers the truth
and every robot's estimates, link frames and health (not the raw bytes, which stay
in each robot's own log for ``field replay``), so ``field review`` sees the fleet.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from field.recorder import LoggedMessage, RunRecorder, read_log

FLEET_TOPICS = ("targets", "slam/odometry", "links", "diagnostics")


def load_truth(path: Path) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """(times, robot [x, y, z, yaw] rows by id, target state rows by id)."""
    times, robots, targets = [], defaultdict(list), defaultdict(list)
    for line in path.read_text().splitlines():
        row = json.loads(line)
        times.append(row["t"])
        for k, v in row["robots"].items():
            robots[k].append(v)
        for k, v in row["targets"].items():
            targets[k].append(v)
    return (
        np.asarray(times),
        {k: np.asarray(v) for k, v in robots.items()},
        {k: np.asarray(v) for k, v in targets.items()},
    )


def _interp(times: np.ndarray, rows: np.ndarray, t: float) -> np.ndarray:
    return np.array([np.interp(t, times, rows[:, j]) for j in range(rows.shape[1])])


def robot_records(run_dir: Path, robots: list[str]) -> dict[str, list[LoggedMessage]]:
    """Each robot's fleet-log topics (``FLEET_TOPICS``), read once for both the summary
    and the fleet log (reading a robot log is most of their cost)."""
    out = {}
    for robot in robots:
        topics = {f"/{robot}/{name}" for name in FLEET_TOPICS}
        out[robot] = list(read_log(run_dir / robot / "run.mcap", topics))
    return out


def summarize(
    run_dir: Path,
    robots: list[str],
    wall_s: float,
    reference: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
    records: dict[str, list[LoggedMessage]] | None = None,
) -> dict[str, Any]:
    """The run's summary (module docstring); ``reference`` (``field.reference.solve``)
    adds ``rmse_vs_centralized`` against the centralized target estimates, and the
    centralized estimates' own RMSE vs truth (``centralized``: a batch smoother, so
    expect it below the robots' filtered estimates). ``records``: :func:`robot_records`,
    read here when not given."""
    times, _, truth_targets = load_truth(run_dir / "truth.jsonl")
    records = records or robot_records(run_dir, robots)
    out: dict[str, Any] = {
        "robots": {},
        "links": {},
        "wall_s": wall_s,
        "sim_s": float(times[-1]) if times.size else 0.0,
    }
    for robot in robots:
        errors: dict[str, list[np.ndarray]] = defaultdict(list)
        central: dict[str, list[float]] = defaultdict(list)
        nees: dict[str, list[float]] = defaultdict(list)
        links: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
        for m in records[robot]:
            if m.topic not in (f"/{robot}/targets", f"/{robot}/links"):
                continue
            msg = m.message
            if m.topic == f"/{robot}/targets":
                tid, t = msg.target_id, m.log_time
                if tid not in truth_targets or not times[0] <= t <= times[-1]:
                    continue
                e = np.asarray(msg.state) - _interp(times, truth_targets[tid], t)
                cov = np.asarray(msg.covariance).reshape(4, 4)
                errors[tid].append(e)
                nees[tid].append(float(e @ np.linalg.solve(cov, e)))
                if reference and tid in reference:
                    ref_times, ref_means = reference[tid]
                    if ref_times.size and ref_times[0] - 1e-6 <= t <= ref_times[-1] + 1e-6:
                        c = _interp(ref_times, ref_means, t)
                        d = np.asarray(msg.state) - c
                        central[tid].append(float(d[0] ** 2 + d[2] ** 2))
            elif msg.direction == "out":
                link = links[msg.peer]
                link["bytes"] += int(msg.bytes)
                link["bytes_homogeneous"] += int(msg.bytes_homogeneous)
                link["messages" if msg.kind != "ack" else "acks"] += 1
            elif msg.status != "ok":
                links[msg.peer]["rejected"] += 1
        out["robots"][robot] = {
            tid: {
                "rmse_vs_truth": float(np.sqrt(np.mean([e[0] ** 2 + e[2] ** 2 for e in errs]))),
                "rmse_vs_centralized": (
                    float(np.sqrt(np.mean(central[tid]))) if central.get(tid) else None
                ),
                "nees_mean": float(np.mean(nees[tid])),
                "estimates": len(errs),
            }
            for tid, errs in sorted(errors.items())
        }
        for peer, link in links.items():
            out["links"][f"{robot}->{peer}"] = {
                "bytes": link["bytes"],
                "bytes_homogeneous": link["bytes_homogeneous"],
                "messages": link["messages"],
                "acks": link["acks"],
                "rejected": link["rejected"],
            }
    if reference:
        out["centralized"] = {
            tid: {"rmse_vs_truth": _rmse_vs_truth(ref_times, ref_means, times, truth_targets[tid])}
            for tid, (ref_times, ref_means) in sorted(reference.items())
            if tid in truth_targets
        }
    return out


def _rmse_vs_truth(
    ref_times: np.ndarray, ref_means: np.ndarray, times: np.ndarray, truth: np.ndarray
) -> float | None:
    """Position RMSE of the centralized (batch, smoothed) estimates on their grid."""
    sq = []
    for t, m in zip(ref_times, ref_means, strict=True):
        if times[0] <= t <= times[-1]:
            e = m - _interp(times, truth, float(t))
            sq.append(e[0] ** 2 + e[2] ** 2)
    if not sq:
        return None
    return float(np.sqrt(np.mean(sq)))


def write_fleet_log(
    run_dir: Path, robots: list[str], records: dict[str, list[LoggedMessage]] | None = None
) -> Path:
    """``run_dir/run.mcap``: truth plus every robot's estimates, links and health
    (``records``: :func:`robot_records`, read here when not given)."""
    path = run_dir / "run.mcap"
    times, truth_robots, truth_targets = load_truth(run_dir / "truth.jsonl")
    with RunRecorder(path) as rec:
        for i, t in enumerate(times):
            for robot, rows in truth_robots.items():
                x, y, z, yaw = rows[i]
                q = [0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)]
                rec.truth_pose(robot, float(t), [x, y, z], q)
            for tid, rows in truth_targets.items():
                rec.truth_target(tid, float(t), rows[i])
        for logged in (records or robot_records(run_dir, robots)).values():
            for m in logged:
                rec.write(m.topic, m.msgtype, m.log_time, m.message)
    return path
