"""A soak test: does every robot node of an emulated fleet run long without degrading?

``field soak`` runs ``field sim`` (no centralized reference: a long run's batch solve
would dwarf the run) and, every ``every_s`` wall seconds, samples each robot node
process and its SLAM job worker (``field.proc_stats``: RSS, CPU). Afterwards it reads
each node's periodic ``backlog`` and ``link/<peer>`` health records from its run log
and the run's ``summary.json``, and judges the run against ``Criteria``:

- memory: RSS growth, the least-squares slope over the samples after the warm-up
  (the first ``warmup`` fraction of the run: start-up allocations and caches filling
  are left out), at most ``max_growth_mb_per_h`` per process (a node's child process
  seen in fewer than ``MIN_SAMPLES`` samples is a short-lived helper, listed only);
- keeping up: the node's lag (node time minus the SLAM watermark) at most
  ``max_lag_s`` and its event queue not growing (last quarter of the run vs the first);
- links: none degraded (an HS-CF link that missed a round or an ack runs HS-CI);
- estimates: every robot's mean NEES per target at most ``max_nees_mean`` (4-D state:
  4 when consistent; the bound catches a diverged filter, not mild overconfidence);
- every process ended cleanly.

A criterion that cannot be judged (too few samples after the warm-up) fails with the
reason: a soak that shows nothing does not pass.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from field.proc_stats import cpu_s, robot_processes, rss_mb
from field.recorder import read_log

#: fewest samples after the warm-up a growth slope is judged from
MIN_SAMPLES = 5


@dataclass(frozen=True)
class Criteria:
    max_growth_mb_per_h: float = 100.0
    max_lag_s: float = 0.5
    max_nees_mean: float = 12.0
    warmup: float = 1 / 3


class ProcessSampler:
    """Samples (wall s, RSS MB, CPU s) of every robot process under pid ``parent``."""

    def __init__(self, parent: int, every_s: float) -> None:
        self.parent, self.every_s = parent, every_s
        self.series: dict[str, list[tuple[float, float, float]]] = {}
        self._stop = threading.Event()
        self._start = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="soak-sampler", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic() - self._start
            for name, pid in robot_processes(self.parent).items():
                rss, cpu = rss_mb(pid), cpu_s(pid)
                if rss is not None and cpu is not None:
                    self.series.setdefault(name, []).append((now, rss, cpu))
            self._stop.wait(self.every_s)

    def stop(self) -> dict[str, list[tuple[float, float, float]]]:
        self._stop.set()
        self._thread.join(10)
        return self.series


def growth(series: list[tuple[float, float, float]], warmup: float) -> dict[str, float]:
    """First/last/max RSS, the RSS slope after the warm-up (MB per wall minute and
    hour; NaN with fewer than ``MIN_SAMPLES`` there), CPU cores over the run."""
    t = np.array([s[0] for s in series])
    rss = np.array([s[1] for s in series])
    late = t >= t[0] + (t[-1] - t[0]) * warmup
    judged = late.sum() >= MIN_SAMPLES and t[late][-1] > t[late][0]
    slope = float(np.polyfit(t[late], rss[late], 1)[0]) * 60 if judged else math.nan
    cores = (series[-1][2] - series[0][2]) / (t[-1] - t[0]) if t[-1] > t[0] else math.nan
    return {
        "rss_first_mb": float(rss[0]),
        "rss_last_mb": float(rss[-1]),
        "rss_max_mb": float(rss.max()),
        "growth_mb_per_min": slope,
        "growth_mb_per_hour": 60 * slope,
        "cpu_cores": float(cores),
        "samples": len(series),
        "samples_after_warmup": int(late.sum()),
    }


def node_backlog(log: Path, robot: str) -> dict[str, Any]:
    """A node's ``backlog`` health records (queue, lag) and its links' states, from its log."""
    rows = []
    links: dict[str, dict[str, Any]] = {}
    for m in read_log(log, {f"/{robot}/diagnostics"}):
        for s in m.message.status:
            v = {kv.key: kv.value for kv in s.values}
            if s.name == f"{robot}/backlog":
                rows.append((m.log_time, int(v["queue"]), float(v["lag_s"]), v))
            elif s.name.startswith(f"{robot}/link/"):
                link = links.setdefault(s.name.rsplit("/", 1)[1], {"degraded_at": None})
                link["rule"] = v.get("rule", "")
                if v.get("ok") == "False" and link["degraded_at"] is None:
                    link["degraded_at"], link["reason"] = m.log_time, v.get("reason", "")
    queue = np.array([q for _, q, _, _ in rows])
    lag = np.array([lag for _, _, lag, _ in rows if math.isfinite(lag)])  # none before data
    quarter = max(1, len(rows) // 4)
    last = rows[-1][3] if rows else {}
    return {
        "samples": len(rows),
        "queue_max": int(queue.max()) if rows else 0,
        "queue_p50": float(np.median(queue)) if rows else 0.0,
        "lag_s_p50": float(np.median(lag)) if lag.size else math.nan,
        "lag_s_p99": float(np.percentile(lag, 99)) if lag.size else math.nan,
        "lag_s_max": float(lag.max()) if lag.size else math.nan,
        "growing": bool(rows and queue[-quarter:].mean() > queue[:quarter].mean() + 50),
        "scans_skipped": int(last.get("scans_skipped", 0)),
        "detections_late": int(last.get("estimator/detections_late", 0)),
        "rounds": int(last.get("rounds", 0)),
        "rounds_missed": int(last.get("estimator/rounds_missed", 0)),
        "links": links,
    }


@dataclass
class Verdict:
    failures: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return not self.failures


def judge(
    processes: dict[str, dict[str, float]],
    backlogs: dict[str, dict[str, Any]],
    summary: dict[str, Any] | None,
    exit_codes: dict[str, int],
    criteria: Criteria,
) -> Verdict:
    """Every way the run fails ``criteria``, in words a reader can act on."""
    verdict = Verdict()
    fail = verdict.failures.append
    for name, code in exit_codes.items():
        if code != 0:
            fail(f"{name} exited with {code} (its process.log says why)")
    if not processes:
        fail("no robot process was sampled (see the sim's console, sim.log)")
    for name, p in processes.items():
        rate = p["growth_mb_per_hour"]
        if "/" in name and p["samples"] < MIN_SAMPLES:
            continue  # a node's short-lived helper process (seen in fewer samples): no leak
        if math.isnan(rate):
            fail(
                f"{name}: memory growth not judged: {p['samples_after_warmup']} samples after "
                f"the warm-up, {MIN_SAMPLES} needed (run longer or sample more often)"
            )
        elif rate > criteria.max_growth_mb_per_h:
            fail(f"{name}: RSS grows {rate:.0f} MB/h > {criteria.max_growth_mb_per_h:g} MB/h")
    for robot, b in backlogs.items():
        if b["samples"] == 0:
            fail(f"{robot}: no backlog health records in its log")
            continue
        if math.isnan(b["lag_s_max"]):
            fail(f"{robot}: no SLAM watermark in its backlog records: SLAM never had data")
        elif b["lag_s_max"] > criteria.max_lag_s:
            fail(f"{robot}: lag reached {b['lag_s_max']:.2f} s > {criteria.max_lag_s:g} s")
        if b["growing"]:
            fail(f"{robot}: event queue growing (max {b['queue_max']})")
        for peer, link in b["links"].items():
            if link["degraded_at"] is not None:
                fail(
                    f"{robot}->{peer}: degraded to {link['rule']} at {link['degraded_at']:.1f} s: "
                    f"{link.get('reason', '')}"
                )
    if summary is None:
        fail("no summary.json: the run did not finish")
    else:
        for robot, targets in summary["robots"].items():
            for tid, row in targets.items():
                if not row["nees_mean"] <= criteria.max_nees_mean:
                    fail(
                        f"{robot}/{tid}: NEES mean {row['nees_mean']:.1f} > "
                        f"{criteria.max_nees_mean:g}"
                    )
    return verdict


def report(
    processes: dict[str, dict[str, float]],
    backlogs: dict[str, dict[str, Any]],
    verdict: Verdict,
    criteria: Criteria,
) -> dict[str, Any]:
    """The soak's JSON report (``soak.json`` in the run directory)."""
    return {
        "passed": verdict.passed,
        "failures": verdict.failures,
        "criteria": asdict(criteria),
        "processes": processes,
        "backlog": backlogs,
    }


def process_cells(p: dict[str, float], b: dict[str, Any] | None) -> list[str]:
    """A process's table cells: RSS first / last / max, growth, CPU, lag p50 / max."""
    lag = f"{b['lag_s_p50']:.3f} / {b['lag_s_max']:.3f}" if b else "-"
    return [
        f"{p['rss_first_mb']:.0f} / {p['rss_last_mb']:.0f} / {p['rss_max_mb']:.0f}",
        f"{p['growth_mb_per_hour']:.0f}",
        f"{p['cpu_cores']:.2f}",
        lag,
    ]


def markdown(result: dict[str, Any], title: str) -> str:
    """One row per process: memory, growth, CPU, lag, queue; then the verdict."""
    lines = [
        f"# {title}",
        "",
        "| process | RSS first / last / max (MB) | growth (MB/h) | CPU (cores) "
        "| lag p50 / max (s) | queue max | scans skipped |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, p in result["processes"].items():
        b = result["backlog"].get(name)
        cells = [name, *process_cells(p, b)]
        cells += [str(b["queue_max"]), str(b["scans_skipped"])] if b else ["-", "-"]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "passed" if result["passed"] else "FAILED:"]
    lines += [f"- {f}" for f in result["failures"]]
    return "\n".join(lines) + "\n"
