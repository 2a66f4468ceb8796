"""Benchmark of the field runtime: the full-rate two-robot emulation (issue 5).

Runs ``field sim`` (default fleet: husky1 lidar-inertial, husky2 wheel-GPS, every
device at full rate) at several speeds and measures the real-time factor (on
``sim/clock``), each node's backlog (its periodic ``backlog`` health record,
``field.node``), CPU per process (``/proc/<pid>/stat``), bytes/s per link
(``summary.json``) and the detection-to-fused-estimate latency (detections and
after-detection estimates seen on Zenoh by this process; raw-tap arrival stamps,
``/<robot>/targets_fast`` records and the journal's round closes in the run log).
``DEFINITIONS`` below says exactly what each number is; it is printed with the table.
Rows: speeds 1-3x; at 1x also a 50 ms detector latency (a camera detector's), the
estimator threads at SCHED_FIFO (``runtime.estimator_realtime``; the SCHED_FIFO rows are
skipped when this process may not give it), that with the robots' Zenoh threads at
SCHED_FIFO above them (``runtime.zenoh_realtime``), that with the node's other threads
at SCHED_FIFO below them (``runtime.node_realtime``: the robot configs' runtime, the
latency goal's row, ``GOAL_ROW``), and that with sim_hw's Zenoh threads favoured, with
the device process, and with husky1 on a CPU of its own (CPU affinity).

``.venv/bin/python benchmarks/field.py [--quick] [--resume] [--repeats N]`` writes
benchmarks/results/field.{json,md}; ``--repeats N`` runs the goal's row N more times.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import _paths  # noqa: F401  (before any project import: see _paths.py)
import numpy as np
from _fleet import fleet_copy
from _procs import Pinner, each_thread, two_cpus
from _results import RESULTS, publish

from drivers.zenoh_config import published_at, zenoh_config
from drivers.zenoh_receiver import SubscriberThread
from estimation.fusion.messages import FusionMessage
from estimation.fusion.wire import decode
from field.clock import SimClockFollower
from field.config import RuntimeConfig, load_robot_config
from field.journal import CLOSE_ROUND, MEASUREMENT
from field.latency import read_latency
from field.machine import machine
from field.priority import PriorityError, check_priority, zenoh_threads
from field.proc_stats import children, cpu_s, role
from field.recorder import from_ros_time, read_log, read_metadata
from field.soak import node_backlog

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = ("husky1", "husky2")
#: SCHED_FIFO priority of the estimator threads in the real-time rows (field/priority.py)
REALTIME = 10
#: the SCHED_FIFO priority of the robots' Zenoh threads in the row that raises them
#: (``runtime.zenoh_realtime``): above the estimators, so a sample is received at once
ZENOH_REALTIME = 11
#: the SCHED_FIFO priority of the node's other threads in the row that sets it
#: (``runtime.node_realtime``): below the estimators, above every normal thread
NODE_REALTIME = 9
#: the benchmark's own threads in those rows: above every thread it observes, so that
#: it stamps an arrival when it happens (at 5, below the nodes, its own wait behind
#: them read as a "transit out" of 27 ms p99 that a subscriber above them never saw)
OBSERVER_REALTIME = 12
#: sim_hw's Zenoh threads in the row that favours them: as high as the observer's
SIM_HW_REALTIME = 12
#: the latency goal's row, which ``--repeats`` runs again: the robot configs' runtime
#: (launch_configs/husky*.yaml) with a camera's 50 ms detector latency, at 1x
GOAL_ROW = (1.0, 60.0, 0.05, REALTIME, False, ZENOH_REALTIME, None, False, NODE_REALTIME)
EPS = 1e-9


# ---------------------------------------------------------------------- live sampling
def _all_threads(policy: int, priority: int) -> None:
    """Every thread of this process to ``policy`` at ``priority`` (Linux)."""
    param = os.sched_param(priority)
    each_thread(os.getpid(), lambda tid: os.sched_setscheduler(tid, policy, param))


class Sampler:
    """Samples sim time and each child process's CPU time while ``field sim`` runs."""

    def __init__(
        self, sim_pid: int, run_dir: Path, realtime: int | None = None,
        sim_hw_zenoh: int | None = None,
    ) -> None:  # fmt: skip
        """``realtime``: once subscribed, every thread of this process (Zenoh's and the
        subscriptions' receiving threads included) at that SCHED_FIFO priority, so that
        on a loaded machine the observer's own scheduling does not add to the latencies
        it measures;
        ``sim_hw_zenoh``: sim_hw's Zenoh threads at that SCHED_FIFO priority, as they
        appear (its sends do not wait for the robots' favoured threads)."""
        self.sim_pid, self.run_dir, self.realtime = sim_pid, run_dir, realtime
        self.sim_hw_zenoh = sim_hw_zenoh
        self._favoured: set[int] = set()
        self.clock_samples: list[tuple[float, float]] = []  # (wall, sim)
        self.cpu: dict[str, list[tuple[float, float]]] = {}  # name -> (wall, cpu s)
        self.samples: list[tuple[float, str, str, Any]] = []  # (wall, robot, kind, payload)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        import zenoh

        launches = [self.run_dir / robot / "launch.yaml" for robot in ROBOTS]
        while not all(p.exists() for p in launches) and not self._stop.wait(0.1):
            pass
        if self._stop.is_set():
            return
        time.sleep(0.2)  # written in one go by field.sim; let it finish
        configs = [load_robot_config(p).zenoh for p in launches]
        # sim_hw (clock, detections) and each robot (its estimates): peers do not route
        endpoints = [configs[0].connect[0], *(e for z in configs for e in z.listen)]
        session = zenoh.open(zenoh_config(connect=endpoints))
        clock = SimClockFollower(session)
        subs = [
            SubscriberThread(
                session,
                key,
                functools.partial(self._on_sample, robot, kind),
                name=f"{kind}-{robot}",
            )
            for robot in ROBOTS
            for kind, key in (
                ("det", f"fleet/{robot}/detections"),
                ("fast", f"fleet/{robot}/estimate/targets_fast"),
            )
        ]
        if self.realtime:
            _all_threads(os.SCHED_FIFO, self.realtime)
        try:
            while not self._stop.wait(0.25):
                now = time.monotonic()
                self.clock_samples.append((now, clock.now()))
                for pid in children(self.sim_pid):
                    name, cpu = role(pid), cpu_s(pid)
                    if name == "sim_hw" and self.sim_hw_zenoh:
                        self._favour(pid, self.sim_hw_zenoh)
                    if name in ROBOTS and cpu is not None:  # + its SLAM worker process
                        cpu += sum(cpu_s(c) or 0.0 for c in children(pid))
                    if name is not None and cpu is not None:
                        self.cpu.setdefault(name, []).append((now, cpu))
        finally:
            if self.realtime:
                _all_threads(os.SCHED_OTHER, 0)
            for sub in subs:
                sub.close()
            clock.close()
            session.close()

    def _favour(self, pid: int, priority: int) -> None:
        for tid in set(zenoh_threads(pid)) - self._favoured:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
            self._favoured.add(tid)

    def _on_sample(self, robot: str, kind: str, sample: Any) -> None:
        """Arrival of a detection or a fast estimate, on its receiving thread: wall
        (monotonic), and its publisher's ``put`` on the real-time clock (its Zenoh
        timestamp, ``published_at``; NaN without one)."""
        now, real = time.monotonic(), time.time()
        put = published_at(sample)
        try:
            payload = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        with self._lock:
            self.samples.append((now, robot, kind, (payload, real, put)))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(10)

    def run_phase(self) -> tuple[float, float, float, float]:
        """(wall start, wall end, sim start, sim end) of the phase where sim time moved:
        the first and the last clock sample strictly inside it. The samples just outside
        (sim time still 0, or already at its end) are up to one sampling period (0.25 s)
        away from the start and end, which made a run paced at 1x read as 0.99x."""
        first, last = self.clock_samples[0][1], max(s for _, s in self.clock_samples)
        inside = [(w, s) for w, s in self.clock_samples if first < s < last]
        if len(inside) < 2:
            raise RuntimeError("sim time never moved on sim/clock (sampler saw no clock)")
        (w0, s0), (w1, s1) = inside[0], inside[-1]
        return w0, w1, s0, s1

    def cpu_share(self, name: str, t0: float, t1: float) -> float:
        rows = [(w, c) for w, c in self.cpu.get(name, []) if t0 <= w <= t1]
        if len(rows) < 2:
            return math.nan
        return (rows[-1][1] - rows[0][1]) / (rows[-1][0] - rows[0][0])

    def fast_wall_latency(self, robot: str, dt: float) -> dict[str, Any]:
        """Detection on Zenoh → first ``targets_fast`` listing it on Zenoh (wall s), as
        seen here; and by Zenoh timestamps (real time): ``e2e`` from the detector's put
        to the estimate's arrival here, ``out`` from the node's put of that estimate to
        its arrival here, ``here`` from the detector's put to the detection's arrival
        here (the sender's and Zenoh's part of the robot's transit in)."""
        with self._lock:
            samples = list(self.samples)
        waiting: dict[tuple[str, int], tuple[float, float]] = {}  # -> (wall, detector put)
        delays, e2e, out, here = [], [], [], []
        for wall, r, kind, (payload, real, put) in samples:
            if r != robot:
                continue
            if kind == "det":
                here.append(real - put)
                key = (payload["target_id"], round(payload["stamp"] / dt))
                waiting.setdefault(key, (wall, put))
                continue
            for d in payload.get("detections", []):
                arrived = waiting.pop((d["id"], round(d["stamp"] / dt)), None)
                if arrived is not None:
                    delays.append(wall - arrived[0])
                    e2e.append(real - arrived[1])
                    out.append(real - put)
        return {
            "matched": len(delays),
            "unmatched": len(waiting),
            **_percentiles(delays),
            "e2e": _percentiles([x for x in e2e if x == x]),
            "out": _percentiles([x for x in out if x == x]),
            "here": _percentiles([x for x in here if x == x]),
        }


# ---------------------------------------------------------------------- log analysis
#: the device whose stamps move each engine's ``horizon()`` (estimation/slam): the wheel
#: odometry (base) for wheel-GPS, the IMU (autopilot) for lidar-inertial
HORIZON_DEVICES = {"wheel_gps": {"base"}, "lidar_inertial": {"autopilot"}}


def latency(robot_dir: Path, robot: str) -> dict[str, Any]:
    """Detection receive stamp → close of the first round including it; round stamp → close."""
    log = robot_dir / "run.mcap"
    config = load_robot_config(robot_dir / "config.yaml")
    horizon_devices = HORIZON_DEVICES.get(config.slam.engine.value)
    dt, period = config.tracking.dt_s, config.fusion.period_s
    start = float(read_metadata(log)["run"]["start"])
    arrivals: list[tuple[float, float]] = []  # (arrival stamp, detection stamp) by index
    target_ids: list[str] = []
    for m in read_log(log, {f"/{robot}/raw/detections/detections"}, file_order=True):
        sent = json.loads(bytes(m.message.data))
        arrivals.append((float(m.message.stamp_s), float(sent["stamp"])))
        target_ids.append(str(sent["target_id"]))
    fast: dict[str, list[tuple[float, float]]] = {}  # target -> (publication, state stamp)
    for m in read_log(log, {f"/{robot}/targets_fast"}):
        fast.setdefault(m.message.target_id, []).append(
            (m.log_time, from_ros_time(m.message.stamp))
        )
    used: list[tuple[str, float, float]] = []  # (target, snapped stamp, arrival)
    watermark_wait: list[float] = []
    above_watermark: list[tuple[float, float]] = []  # (snapped, arrival): SLAM not there yet
    pending: list[tuple[float, float]] = []  # (snapped stamp, arrival) waiting for a round
    det_latency, round_latency = [], []
    watermark, tracking_time, closed, late, unmatched = -math.inf, -math.inf, 0, 0, 0

    def round_stamp(k: int) -> float:
        return round(start / dt) * dt + (k + 1) * period

    for m in read_log(log, {f"/{robot}/journal"}, file_order=True):
        e = m.message
        t = from_ros_time(e.stamp)
        if e.kind == MEASUREMENT and e.source == "detections":
            index = int(e.index)
            if index >= len(arrivals) or abs(arrivals[index][1] - t) > 1e-6:
                unmatched += 1
                continue
            snapped = round(arrivals[index][1] / dt) * dt
            if snapped < tracking_time - EPS:
                late += 1
                continue
            tracking_time = max(tracking_time, min(snapped, round_stamp(closed)))
            pending.append((snapped, arrivals[index][0]))
            used.append((target_ids[index], snapped, arrivals[index][0]))
            if snapped <= watermark + EPS:
                watermark_wait.append(0.0)
            else:
                above_watermark.append((snapped, arrivals[index][0]))
        elif e.kind == MEASUREMENT:
            if horizon_devices is not None and e.source not in horizon_devices:
                continue
            watermark = max(watermark, t)
            passed = [(sn, a) for sn, a in above_watermark if sn <= watermark + EPS]
            watermark_wait += [max(0.0, t - a) for _, a in passed]
            above_watermark = [(sn, a) for sn, a in above_watermark if sn > watermark + EPS]
            if watermark >= round_stamp(closed):
                tracking_time = max(tracking_time, round_stamp(closed))  # the round opened
        elif e.kind == CLOSE_ROUND:
            stamp, closes_at = round_stamp(closed), t
            round_latency.append(closes_at - stamp)
            keep = []
            for snapped, arrival in pending:
                if snapped <= stamp + EPS:
                    det_latency.append(closes_at - arrival)
                else:
                    keep.append((snapped, arrival))
            pending = keep
            closed += 1
            tracking_time = max(tracking_time, stamp)
    sends: dict[float, float] = {}  # round stamp -> first send of our message for it
    for m in read_log(log, {f"/{robot}/links"}):
        frame = m.message
        if frame.direction == "out" and frame.kind != "ack":
            msg = decode(bytes(frame.data))
            if isinstance(msg, FusionMessage):
                sends.setdefault(round(msg.stamp, 6), m.log_time)
    send_delay = [t - stamp for stamp, t in sends.items()]
    fast_latency, fast_missing = [], 0
    for target, snapped, arrival in used:
        first = next(
            (
                pub
                for pub, state in fast.get(target, [])
                if state >= snapped - EPS and pub >= arrival - EPS
            ),
            None,
        )
        if first is None:
            fast_missing += 1
        else:
            fast_latency.append(first - arrival)
    return {
        "detections_used": len(det_latency),
        "detections_fast": len(fast_latency),
        "detections_fast_missing": fast_missing,
        "fast_sim_s": _percentiles(fast_latency),
        "watermark_wait_sim_s": _percentiles(watermark_wait),
        "detections_late": late,
        "detections_unmatched": unmatched,
        "detection_sim_s": _percentiles(det_latency),
        "round_close_sim_s": _percentiles(round_latency),
        "round_send_sim_s": _percentiles(send_delay),
    }


def _percentiles(values: list[float]) -> dict[str, float]:
    if not values:
        return {"p50": math.nan, "p99": math.nan, "max": math.nan}
    a = np.asarray(values)
    return {
        "p50": float(np.percentile(a, 50)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
    }


# ---------------------------------------------------------------------- one run
def run_once(
    speed: float,
    duration: float,
    work: Path,
    latency_s: float = 0.0,
    realtime: int | None = None,
    own_core: bool = False,
    zenoh_realtime: int | None = None,
    sim_hw_zenoh: int | None = None,
    device_process: bool = False,
    node_realtime: int | None = None,
) -> dict[str, Any]:
    """One ``field sim`` run; ``own_core``: husky1 (with its SLAM worker) pinned to one
    CPU and everything else to the other, as when each robot has its own computer;
    ``realtime`` / ``zenoh_realtime``: the robots' ``runtime.estimator_realtime`` /
    ``zenoh_realtime``; ``sim_hw_zenoh``: sim_hw's Zenoh threads' SCHED_FIFO priority
    (the emulated devices send as separate hardware would, not waiting for the robots'
    CPUs); ``device_process`` / ``node_realtime``: the robots' ``runtime.device_process``
    / ``node_realtime``."""
    name = f"speed{speed:g}" + (f"-lat{latency_s:g}" if latency_s else "")
    name += (f"-rt{realtime}" if realtime else "") + ("-owncore" if own_core else "")
    name += f"-zrt{zenoh_realtime}" if zenoh_realtime else ""
    name += f"-simzrt{sim_hw_zenoh}" if sim_hw_zenoh else ""
    name += "-dp" if device_process else ""
    name += f"-nrt{node_realtime}" if node_realtime else ""
    run_dir = work / name
    shutil.rmtree(run_dir, ignore_errors=True)  # the sampler waits for a fresh launch.yaml
    cmd = [sys.executable, "-m", "field.cli", "sim", "--speed", str(speed)]
    runtime = {"estimator_realtime": realtime, "zenoh_realtime": zenoh_realtime,
               "device_process": device_process, "node_realtime": node_realtime}  # fmt: skip
    runtime = {k: v for k, v in runtime.items() if v}
    if latency_s or runtime:
        sections = {"runtime": runtime} if runtime else None
        fleet = fleet_copy(work / f"fleet-{name}.yaml", robot_sections=sections,
                           detector_latency_s=latency_s)  # fmt: skip
        cmd.append(str(fleet))
    cmd += ["--duration", str(duration), "--run-dir", str(run_dir), "--no-reference"]
    rest, own = two_cpus() if own_core else (0, 0)
    t0 = time.monotonic()
    proc = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        preexec_fn=(lambda: os.sched_setaffinity(0, {rest})) if own_core else None,
    )  # fmt: skip
    pinner = Pinner(proc.pid, ROBOTS[0], own) if own_core else None
    if pinner is not None:
        pinner.start()
    sampler = Sampler(proc.pid, run_dir, OBSERVER_REALTIME if realtime else None, sim_hw_zenoh)
    out, _ = proc.communicate(timeout=duration / max(speed, 0.1) * 4 + 240)
    sampler.stop()
    if proc.returncode != 0:
        raise RuntimeError(f"field sim failed ({proc.returncode}):\n{out[-3000:]}")
    if pinner is not None and not pinner.stop():
        raise RuntimeError(f"{ROBOTS[0]}'s node process was never found to pin")
    w0, w1, s0, s1 = sampler.run_phase()
    summary = json.loads((run_dir / "summary.json").read_text())
    sim_s = summary["sim_s"]
    result: dict[str, Any] = {
        "speed": speed,
        "detector_latency_s": latency_s,
        "estimator_realtime": realtime,
        "zenoh_realtime": zenoh_realtime,
        "sim_hw_zenoh_realtime": sim_hw_zenoh,
        "device_process": device_process,
        "node_realtime": node_realtime,
        "own_core": own_core,
        "duration": duration,
        "sim_s": sim_s,
        "wall_total_s": time.monotonic() - t0,
        "wall_run_phase_s": w1 - w0,
        "real_time_factor": (s1 - s0) / (w1 - w0),
        "load_avg_1m_after": os.getloadavg()[0],
        "cpu_core_share": {name: sampler.cpu_share(name, w0, w1) for name in (*ROBOTS, "sim_hw")},
        "links_bytes_per_sim_s": {
            name: link["bytes"] / sim_s for name, link in summary["links"].items()
        },
        "links_bytes_per_wall_s": {
            name: link["bytes"] / (w1 - w0) for name, link in summary["links"].items()
        },
        "links_counts": {
            name: {k: link[k] for k in ("messages", "acks", "rejected")}
            for name, link in summary["links"].items()
        },
        "robots": {},
    }
    for robot in ROBOTS:
        robot_dir = run_dir / robot
        lat = latency(robot_dir, robot)
        keys = ("detection_sim_s", "round_close_sim_s", "round_send_sim_s", "fast_sim_s")
        for key in (*keys, "watermark_wait_sim_s"):
            lat[key.replace("sim_s", "wall_ms")] = {
                k: 1000 * v / speed for k, v in lat[key].items()
            }
        dt = load_robot_config(robot_dir / "config.yaml").tracking.dt_s
        wall = sampler.fast_wall_latency(robot, dt)
        lat["fast_zenoh_wall_ms"] = {
            k: (1000 * v if k in ("p50", "p99", "max") else v)
            for k, v in wall.items()
            if k not in ("e2e", "out", "here")
        }
        for key in ("e2e", "out", "here"):
            lat[f"zenoh_{key}_ms"] = {k: 1000 * v for k, v in wall[key].items()}
        result["robots"][robot] = {
            "backlog": node_backlog(robot_dir / "run.mcap", robot),
            "latency": lat,
            "node_latency": read_latency(robot_dir / "run.mcap", robot),
            "nees_mean_common": float(
                np.mean([summary["robots"][robot][t]["nees_mean"] for t in ("t1", "t2", "t5")])
            ),
        }
    return result


def _row_key(run: dict[str, Any]) -> tuple[Any, ...]:
    """A run's plan entry: (speed, sim s, detector latency, SCHED_FIFO, own core, the
    Zenoh threads' SCHED_FIFO, sim_hw's Zenoh threads' SCHED_FIFO, device process, the
    node's other threads' SCHED_FIFO)."""
    duration = run.get("duration", float(round(run["sim_s"])))  # files from before the key
    return (run["speed"], duration, run["detector_latency_s"], run.get("estimator_realtime"),
            run.get("own_core", False), run.get("zenoh_realtime"),
            run.get("sim_hw_zenoh_realtime"), run.get("device_process", False),
            run.get("node_realtime"))  # fmt: skip


def realtime_permitted() -> bool:
    """Whether a thread of this process may take SCHED_FIFO ``REALTIME`` (the real-time
    rows need it): tried in a throwaway thread (field/priority.py)."""
    try:
        check_priority(RuntimeConfig(estimator_realtime=REALTIME))
    except PriorityError as err:
        print(f"skipping the SCHED_FIFO rows: {err}", file=sys.stderr)
        return False
    return True


# ---------------------------------------------------------------------- report
def keeps_up(b: dict[str, Any]) -> bool:
    """No lidar scan skipped, lag below one fusion period (0.5 s), queue not growing."""
    return b["scans_skipped"] == 0 and b["lag_s_max"] < 0.5 and not b["growing"]


def _sched(run: dict[str, Any]) -> str:
    realtime = run.get("estimator_realtime")
    text = f"SCHED_FIFO {realtime}" if realtime else "normal"
    if run.get("zenoh_realtime"):
        text += f", Zenoh threads SCHED_FIFO {run['zenoh_realtime']}"
    if run.get("node_realtime"):
        text += f", the node's other threads SCHED_FIFO {run['node_realtime']}"
    if run.get("device_process"):
        text += ", device process"
    if run.get("sim_hw_zenoh_realtime"):
        text += f", sim_hw's Zenoh threads SCHED_FIFO {run['sim_hw_zenoh_realtime']}"
    return text + (f", {ROBOTS[0]} own core" if run.get("own_core") else "")


def _ms(node_latency: dict[str, Any], series: str, stat: str = "p99_ms") -> str:
    """A node latency statistic in ms, or "-" when the series had no sample."""
    value = node_latency.get(series, {}).get(stat)
    return "-" if value is None else f"{value:.1f}"


def _num(x: float) -> str:
    return "-" if x != x else f"{x:.1f}"


def _pair(stats: dict[str, float] | None) -> str:
    """'p50 / p99' of a benchmark-side series in ms, '-' when absent or empty."""
    return "-" if not stats else f"{_num(stats['p50'])} / {_num(stats['p99'])}"


def _here_p99(latency: dict[str, Any]) -> float:
    """The detector's put → this benchmark, p99 (ms; NaN in runs before it was kept)."""
    return float(latency.get("zenoh_here_ms", {}).get("p99", math.nan))


def _repeats_table(report: dict[str, Any]) -> list[str]:
    """The goal row and its ``--repeats`` runs, one line each, then the medians."""
    runs = [r for r in report["runs"] if _row_key(r) == GOAL_ROW] + report.get("repeats", [])
    if len(runs) < 2:
        return []
    lines = [
        "",
        f"The latency goal's row again ({_sched(runs[0])}, a camera's 50 ms, 1x; "
        f"`--repeats`: {len(runs) - 1} more runs after the table's, one after the "
        "other), p99 in ms, lidar / wheel-GPS robot:",
        "",
        "| run | RTF | det→fused (goal column) | in-node total | e2e | to here "
        "| load 1 min after |",
        "|---|---|---|---|---|---|---|",
    ]
    cols: dict[str, list[list[float]]] = {k: [] for k in ("goal", "node", "e2e", "here")}
    for i, r in enumerate(runs, 1):
        row = {
            "goal": [r["robots"][b]["latency"]["fast_zenoh_wall_ms"]["p99"] for b in ROBOTS],
            "node": [r["robots"][b]["node_latency"]["total"]["p99_ms"] for b in ROBOTS],
            "e2e": [r["robots"][b]["latency"]["zenoh_e2e_ms"]["p99"] for b in ROBOTS],
            "here": [_here_p99(r["robots"][b]["latency"]) for b in ROBOTS],
        }
        for k, v in row.items():
            cols[k].append(v)
        cells = " | ".join(" / ".join(_num(x) for x in row[k]) for k in cols)
        lines.append(f"| {i} | {r['real_time_factor']:.3f} | {cells} "
                     f"| {r['load_avg_1m_after']:.2f} |")  # fmt: skip
    medians = " | ".join(
        " / ".join(_num(float(np.median([v[j] for v in cols[k]]))) for j in range(len(ROBOTS)))
        for k in cols
    )
    worst = max(x for v in cols["goal"] for x in v)
    lines += [f"| median | | {medians} | |", "",
              f"Worst goal-column p99 over these {len(runs)} runs: {worst:.1f} ms."]  # fmt: skip
    return lines


def markdown(report: dict[str, Any]) -> str:
    m = report["machine"]
    lines = [
        "# Field runtime: two-robot emulation (`field sim`, default fleet)",
        "",
        f"Machine: {m['cpu']}, {m['cores']} cores (shared), Python {m['python']}, "
        f"{m['platform']}; 1-min load at start {m['load_avg_1m']:.2f}.",
        "",
        "| speed | detector latency (ms) | estimator | sim s | RTF | robot | CPU (cores) "
        "| queue max "
        "| lag p50 / max (s) "
        "| keeps up | scans skipped | det→fused p50 / p99 / max (ms wall, Zenoh) "
        "| det→fused p50 / p99 (ms, log) | SLAM horizon wait p50 / p99 (ms) "
        "| det→round close p50 / p99 (ms) | round send / close p50, p99 (ms) "
        "| NEES common |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in report["runs"]:
        for robot, row in r["robots"].items():
            b, lat = row["backlog"], row["latency"]
            d, c = lat["detection_wall_ms"], lat["round_close_wall_ms"]
            o, z = lat["round_send_wall_ms"], lat["fast_zenoh_wall_ms"]
            f, w = lat["fast_wall_ms"], lat["watermark_wait_wall_ms"]
            lines.append(
                f"| {r['speed']:g} | {1e3 * r.get('detector_latency_s', 0.0):.0f} "
                f"| {_sched(r)} | {r['sim_s']:.0f} | {r['real_time_factor']:.3f} | {robot} "
                f"| {r['cpu_core_share'][robot]:.2f} | {b['queue_max']} "
                f"| {b['lag_s_p50']:.3f} / {b['lag_s_max']:.3f} | {keeps_up(b)} "
                f"| {b['scans_skipped']} | {z['p50']:.1f} / {z['p99']:.1f} / {z['max']:.1f} "
                f"| {f['p50']:.0f} / {f['p99']:.0f} | {w['p50']:.0f} / {w['p99']:.0f} "
                f"| {d['p50']:.0f} / {d['p99']:.0f} "
                f"| {o['p50']:.0f} / {c['p50']:.0f}, {o['p99']:.0f} / {c['p99']:.0f} "
                f"| {row['nees_mean_common']:.2f} |"
            )
    lines += [
        "",
        "Inside the node (wall time, `time.perf_counter`, last `latency` health record: the "
        "newest 2048 samples per series, field/latency.py):",
        "",
        "| speed | detector latency (ms) | estimator | robot | queue p50 / p99 (ms) "
        "| hold p50 / p99 (ms) | total p50 / p99 / max (ms) "
        "| releasing event wall / CPU / off-CPU p99 (ms) "
        "| off-CPU: run queue / blocked p99 (ms) | longest events: kind p99 (ms) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in report["runs"]:
        for robot, row in r["robots"].items():
            nl = row.get("node_latency", {})
            if not nl:
                continue
            services = sorted(
                (
                    (k.split("/", 1)[1], v["p99_ms"])
                    for k, v in nl.items()
                    if k.startswith("service/") and v.get("n", 0) >= 10
                ),
                key=lambda kv: -kv[1],
            )[:4]
            lines.append(
                f"| {r['speed']:g} | {1e3 * r.get('detector_latency_s', 0.0):.0f} | {_sched(r)} "
                f"| {robot} | {_ms(nl, 'queue', 'p50_ms')} / {_ms(nl, 'queue')} "
                f"| {_ms(nl, 'hold', 'p50_ms')} / {_ms(nl, 'hold')} "
                f"| {_ms(nl, 'total', 'p50_ms')} / {_ms(nl, 'total')} / "
                f"{_ms(nl, 'total', 'max_ms')} "
                f"| {_ms(nl, 'event_wall')} / {_ms(nl, 'event_cpu')} / {_ms(nl, 'event_offcpu')} "
                f"| {_ms(nl, 'event_runq')} / {_ms(nl, 'event_blocked')} "
                f"| {', '.join(f'{k} {v:.1f}' for k, v in services)} |"
            )
    lines += [
        "",
        "Detection to fused estimate, end to end (Zenoh timestamps, real time, one host): "
        "the detector's put → the robot's receiving thread (transit in; 'to here': the "
        "same detection's put → this benchmark's receiving thread, the sender's and "
        "Zenoh's part of it) → queued for the estimator (handoff: 0, as the receiving "
        "thread itself queues it for the estimator thread, field/inputs.py; a reader "
        "thread's hop in results before that) → published (in-node total, from the "
        "queueing) → this benchmark's receiving thread (transit out); e2e: the detector's "
        "put to the estimate's arrival here, the latency a consumer of the estimate sees.",
        "",
        "| speed | detector latency (ms) | estimator | robot | to here p50 / p99 (ms) "
        "| transit in p50 / p99 (ms) "
        "| handoff p50 / p99 (ms) | in-node total p50 / p99 (ms) "
        "| transit out p50 / p99 (ms) | e2e p50 / p99 / max (ms) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in report["runs"]:
        for robot, row in r["robots"].items():
            nl, lat = row.get("node_latency", {}), row["latency"]
            if "zenoh_e2e_ms" not in lat:
                continue
            e2e, out = lat["zenoh_e2e_ms"], lat["zenoh_out_ms"]
            here = lat.get("zenoh_here_ms")  # runs before it was recorded: '-'
            lines.append(
                f"| {r['speed']:g} | {1e3 * r.get('detector_latency_s', 0.0):.0f} | {_sched(r)} "
                f"| {robot} | {_pair(here)} "
                f"| {_ms(nl, 'transit', 'p50_ms')} / {_ms(nl, 'transit')} "
                f"| {_ms(nl, 'handoff', 'p50_ms')} / {_ms(nl, 'handoff')} "
                f"| {_ms(nl, 'total', 'p50_ms')} / {_ms(nl, 'total')} "
                f"| {out['p50']:.1f} / {out['p99']:.1f} "
                f"| {e2e['p50']:.1f} / {e2e['p99']:.1f} / {e2e['max']:.1f} |"
            )
    lines += [
        "",
        "| speed | detector latency (ms) | estimator | link | bytes/s (sim) | bytes/s (wall) "
        "| messages / acks | rule at end | degraded at (sim s): why "
        "| sim_hw CPU (cores) | load 1 min after |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in report["runs"]:
        for name, bps in r["links_bytes_per_sim_s"].items():
            sender, peer = name.split("->")
            counts = r.get("links_counts", {}).get(name, {})
            state = r["robots"][sender]["backlog"].get("links", {}).get(peer, {})
            when = state.get("degraded_at")
            why = f"{when:.1f}: {state.get('reason', '')}" if when is not None else "-"
            lines.append(
                f"| {r['speed']:g} | {1e3 * r.get('detector_latency_s', 0.0):.0f} | {_sched(r)} "
                f"| {name} "
                f"| {bps:.0f} | {r['links_bytes_per_wall_s'][name]:.0f} "
                f"| {counts.get('messages', '?')} / {counts.get('acks', '?')} "
                f"| {state.get('rule', '?')} | {why} "
                f"| {r['cpu_core_share']['sim_hw']:.2f} | {r['load_avg_1m_after']:.2f} |"
            )
    lines += _repeats_table(report)
    lines += ["", report["definitions"], ""]
    return "\n".join(lines)


DEFINITIONS = (
    "detector latency: the emulated detector's processing time (sim_hw/detector.py "
    "`latency_s`; 0 = published at its capture stamp, before the robot's own odometry/IMU "
    "for that instant exists, the worst case; a camera detector on a robot takes tens of "
    "ms, so 50 ms is the realistic case where SLAM has the data when a detection arrives). "
    "estimator: the nodes' estimator threads at normal scheduling or at SCHED_FIFO "
    "(`runtime.estimator_realtime`, field/priority.py: as a robot deployment with "
    "CAP_SYS_NICE would run them; both robots' threads, on the same 2 cores); 'Zenoh "
    "threads SCHED_FIFO 11': also each robot process's Zenoh threads "
    "(`runtime.zenoh_realtime`: the runtime's rx, tx, net, acc, app, and the threads "
    "that take the node's subscriptions, zrx-*, drivers/zenoh_receiver.py), above the "
    "estimators; 'the node's other threads SCHED_FIFO 9': every other thread of each "
    "robot process too (`runtime.node_realtime`: readers, bridges, the run loop), below "
    "the estimators, so that a thread holding the GIL is never starved by normal work "
    "on the machine (these three are the robot configs' runtime); 'device process': "
    "the robots' base, autopilot and lidar drivers in a child process each "
    "(`runtime.device_process`, field/device_host.py; opt-in), its CPU counted in the "
    "robot's; 'sim_hw's Zenoh threads SCHED_FIFO 12': sim_hw's Zenoh threads as well "
    "(set by this benchmark as they appear), so that the emulated devices, which share "
    "the robots' 2 cores here, send without waiting for the robots' favoured threads, "
    "as devices on hardware of their own would; 'husky1 own core': husky1's node and "
    "SLAM worker pinned to one CPU and everything else (husky2, sim_hw, field sim) to "
    "the other, as when every robot has its own computer (Linux CPU affinity); in the "
    "SCHED_FIFO rows this benchmark's own threads (its Zenoh subscriptions) run at "
    "SCHED_FIFO 12, above the threads they observe, so that they stamp an arrival when "
    "it happens. "
    "RTF: sim seconds / wall seconds while sim time moved (sampled on `sim/clock` every "
    "0.25 s, between the first and the last sample inside the run). "
    "CPU: utime+stime of the process (a robot's: with its SLAM worker process) over the "
    "run phase, in cores (1.0 = one core). "
    "queue/lag: the node's `backlog` health record each node second (event queue size; "
    "node time minus the SLAM watermark). keeps up: no lidar scan skipped, lag < 0.5 s "
    "(one fusion period) and the queue not growing (last quarter vs first, > 50 events). "
    "scans skipped: lidar scans dropped by the reader (at most 4 pending, "
    "`NodeInputs.max_pending_scans`; 10 Hz input). "
    "det→fused (the latency goal, p99 <= 20 ms): wall time from a detection's receive to "
    "the publication of the first estimate that includes it, i.e. the first "
    "`fleet/<robot>/estimate/targets_fast` message (published by the node right after a "
    "batch of held detections was processed: SLAM marginal, detection factor and "
    "everything fused so far) that lists the detection. 'Zenoh': measured by the "
    "benchmark process, which subscribes to `fleet/<robot>/detections` and to that key "
    "and takes `time.monotonic()` as each arrives (same process, same Zenoh session: "
    "the delivery delay mostly cancels; it includes the node's queueing behind other "
    "events, the wait for SLAM's horizon and the JSON publication). 'log': the same from "
    "the run log, raw-tap receive stamp to the `/<robot>/targets_fast` record's log time "
    "(sim-clock stamps, 5 ms resolution, divided by the speed). SLAM horizon wait: "
    "receive stamp to the stamp of the first measurement of the engine's horizon device "
    "(wheel odometry for wheel-GPS, IMU for lidar-inertial: estimation/slam horizon()) the "
    "estimator consumed that reaches the detection's (grid-snapped) stamp, 0 when SLAM "
    "was already there: the emulated detector has no processing delay, so a detection "
    "arrives before the robot's own odometry/IMU for its instant (sim-clock stamps, 5 ms "
    "resolution). det→round close (the old definition, kept "
    "for comparison): receive stamp to the close of the first fusion round whose "
    "estimate includes it; it includes the wait for the round (rounds every 0.5 s on "
    "the detection grid) and for the neighbour's message. round send: round stamp to our message "
    "for it leaving (local work: held detections, prediction, message); round close: round "
    "stamp to its close (the neighbour's message fused and, on the HS-CF link, ours "
    "acknowledged; or the timeout: `fusion.cf_timeout_s`, 2 s, for HS-CF). messages / "
    "acks: fusion messages sent and acks sent on the link; rule at end / degraded at: "
    "the link's `link/<peer>` health (an HS-CF link that missed a round or an ack runs "
    "HS-CI for the rest of the run). "
    "Inside the node: queue = the detection queued (by its receiving thread; by a reader "
    "thread in results before field/inputs.py) to the estimator thread taking it "
    "(waiting behind the event in progress and other urgent events), hold = taken to its "
    "fast estimate published (waiting for SLAM's horizon, SLAM marginal, update, "
    "publication), total = their sum; releasing event wall / CPU / off-CPU: the event "
    "that published the detection's estimate, from its start to the publication, in "
    "wall time, in the estimator thread's CPU time, and their difference per detection "
    "(time off a CPU: waiting for a CPU, the GIL, a lock or I/O; field/latency.py); "
    "run queue / blocked: the off-CPU time split into the thread's kernel run delay "
    "(runnable, waiting for a CPU: other processes and threads) and the rest (the GIL, a "
    "lock, I/O: the process's own threads), '-' in runs before that was recorded; "
    "events: time the estimator thread spent on one "
    "event of that kind (a detection arriving meanwhile waits for it; `detections` is a "
    "burst processed as one batch, `slam_job` applying a keyframe registration from the "
    "worker process, `round` opening/closing a fusion round)."
)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="short runs (smoke test)")
    parser.add_argument("--work", default="/tmp/field-bench", help="run directories")
    parser.add_argument("--markdown-only", action="store_true", help="rewrite field.md from JSON")
    parser.add_argument(
        "--resume", action="store_true",
        help="keep the runs of an interrupted benchmark (<work>/field.json) and do the rest",
    )  # fmt: skip
    parser.add_argument(
        "--repeats", type=int, default=0, metavar="N",
        help="run the latency goal's row (the robot configs' runtime) N more times",
    )  # fmt: skip
    args = parser.parse_args()
    if args.markdown_only:
        saved = json.loads((RESULTS / "field.json").read_text())
        (RESULTS / "field.md").write_text(markdown({**saved, "definitions": DEFINITIONS}))
        return 0
    z, rt, n, sim = ZENOH_REALTIME, REALTIME, NODE_REALTIME, SIM_HW_REALTIME
    plan = (  # (speed, sim s, detector latency, estimator SCHED_FIFO, husky1 own core,
        #      Zenoh threads SCHED_FIFO, sim_hw's Zenoh threads SCHED_FIFO, device process,
        #      the node's other threads SCHED_FIFO)
        [(1.0, 15.0, 0.0, None, False, None, None, False, None),
         (1.0, 15.0, 0.05, None, False, None, None, False, None)]
        if args.quick
        else [(1.0, 60.0, 0.0, None, False, None, None, False, None),
              (1.5, 40.0, 0.0, None, False, None, None, False, None),
              (2.0, 40.0, 0.0, None, False, None, None, False, None),
              (3.0, 40.0, 0.0, None, False, None, None, False, None),
              (1.0, 60.0, 0.05, None, False, None, None, False, None),
              (1.0, 60.0, 0.0, rt, False, None, None, False, None),
              (1.0, 60.0, 0.05, rt, False, None, None, False, None),
              (1.0, 60.0, 0.05, rt, False, z, None, False, None),
              (1.0, 60.0, 0.05, rt, False, z, None, False, n),
              (1.0, 60.0, 0.05, rt, False, z, sim, False, n),
              (1.0, 60.0, 0.05, rt, False, z, None, True, n),
              (1.0, 60.0, 0.05, rt, True, z, None, False, n)]
    )  # fmt: skip
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    report: dict[str, Any] = {"machine": machine(), "definitions": DEFINITIONS, "runs": []}
    done: dict[tuple[Any, ...], dict[str, Any]] = {}
    repeats: list[dict[str, Any]] = []
    if args.resume and (work / "field.json").exists():
        saved = json.loads((work / "field.json").read_text())
        report["machine"] = saved["machine"]  # the machine as the first run found it
        done = {_row_key(r): r for r in saved["runs"]}
        repeats = saved.get("repeats", [])[: args.repeats]
    if any(row[3] or row[5] or row[6] or row[8] for row in plan) and not realtime_permitted():
        plan = [row for row in plan if not (row[3] or row[5] or row[6] or row[8])]
    if any(row[4] for row in plan):
        two_cpus()  # refuse before any run, not half-way
    for row in plan:
        speed, duration, latency_s, realtime, own_core, zenoh_rt, sim_zrt, devices, node_rt = row
        kept = done.get(row)
        if kept is not None:
            report["runs"].append(kept)
            continue
        print(f"field sim at speed {speed:g} for {duration:g} s, detector latency "
              f"{latency_s:g} s, estimator SCHED_FIFO {realtime}, own core {own_core}, "
              f"Zenoh threads SCHED_FIFO {zenoh_rt}, sim_hw's {sim_zrt}, device process "
              f"{devices}, node threads SCHED_FIFO {node_rt} ...", flush=True)  # fmt: skip
        run = run_once(speed, duration, work, latency_s, realtime, own_core, zenoh_rt, sim_zrt,
                       devices, node_rt)  # fmt: skip
        report["runs"].append(run)
        (work / "field.json").write_text(json.dumps(report, indent=2))  # kept if a later run fails
    if args.repeats and any(row == GOAL_ROW for row in plan):
        report["repeats"] = repeats
        while len(repeats) < args.repeats:
            print(f"the goal's row again ({len(repeats) + 1} of {args.repeats}) ...", flush=True)
            repeats.append(run_once(*GOAL_ROW[:2], work, *GOAL_ROW[2:]))
            (work / "field.json").write_text(json.dumps(report, indent=2))
    publish("field", report, markdown(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
