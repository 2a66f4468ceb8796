"""``field sim``: the emulated hardware plus one robot process per robot, on real transports.

1. ``python -m sim_hw SCENARIO --hold --truth PATH`` starts the world and every
   device emulator, prints where each device listens, and holds sim time at 0. It
   runs at niceness ``SIM_HW_NICE`` (``field sim --sim-nice``): on a robot the
   devices compute on their own hardware, so in emulation the world should not take
   CPU from the robot processes when the machine is busy
   (``benchmarks/field_variants.py`` compares);
2. each robot's launch config gets the printed URLs for its ``auto`` devices, the
   scenario's datum and start pose, and Zenoh endpoints (every robot listens on a
   port of its own, connects to sim_hw and to its neighbours; with ``router: true``
   in the fleet config, a ``field router`` process connects to sim_hw and every
   robot is a Zenoh client of it instead); each robot runs as ``field run`` in its
   own process, writing ``<run>/<robot>/``;
3. once every robot's liveliness token is up, sim_hw releases the clock; at the
   end of the scenario the robots are stopped with SIGTERM (graceful shutdown);
4. the fleet log ``<run>/run.mcap`` (truth plus every robot's estimates, link
   traffic and health; raw device bytes stay in the robots' own logs) and the
   summary (``field.summary``) are written, then the report (``field review``).
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import yaml

from field.config import ConfigError, RobotConfig, dump
from field.fleet_config import FleetConfig, load_fleet_config
from field.reference_feed import can_build

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_FLEET = ROOT / "launch_configs" / "sim_default.yaml"
SCENARIOS = ROOT / "sim_hw" / "scenarios"
#: niceness of the sim_hw process (module docstring; 0: none)
SIM_HW_NICE = 5
ENDPOINT = re.compile(r"^sim_hw: (\S+)\s+(\S+)\s+(\S+)$")
#: sim_hw's first line: its scenario and how many sim seconds it runs
SCENARIO_LINE = re.compile(r"^sim_hw: scenario .*, (\S+) s at ")
#: sim_hw's ``--progress`` lines
SIM_TIME = re.compile(r"^sim_hw: sim time (\S+) s$")
#: ``field sim``'s own progress (field/progress.py; a plain line off a terminal)
PROGRESS_LABEL = "field sim: sim time"
_PROGRESS_LINE = re.compile(re.escape(PROGRESS_LABEL) + r" (\S+) / ")


def progress_sim_time(output: str) -> float | None:
    """The last sim time a ``field sim``'s plain progress lines in ``output`` gave."""
    found = _PROGRESS_LINE.findall(output)
    return float(found[-1]) if found else None


class SimError(RuntimeError):
    """The emulated run could not start or a process failed; says which and why."""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class SimProcesses:
    sim: subprocess.Popen[str]
    robots: dict[str, subprocess.Popen[str]]
    logs: list[IO[str]]
    router: subprocess.Popen[str] | None = None
    #: sim seconds sim_hw runs (its first line; ``nan`` if it did not say)
    duration_s: float = float("nan")

    def terminate(
        self, timeout: float = 20.0, robots_timeout: float | None = None
    ) -> dict[str, int]:
        """SIGTERM every robot, wait for them, then the router, then sim_hw; returns
        exit codes.

        A process that does not stop within ``timeout`` (robots: ``robots_timeout`` if
        given) is killed (its code is then -9).
        """
        codes = {}
        robots = list(self.robots.items())
        router = [("router", self.router)] if self.router is not None else []
        groups = [
            (robots, robots_timeout or timeout),
            (router, timeout),
            ([("sim_hw", self.sim)], timeout),
        ]
        for group, limit in groups:
            for _, proc in group:
                if proc.poll() is None:
                    proc.send_signal(signal.SIGTERM)
            deadline = time.monotonic() + limit
            for name, proc in group:
                try:
                    codes[name] = proc.wait(max(0.1, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    proc.kill()
                    codes[name] = proc.wait()
        for log in self.logs:
            log.close()
        return codes


def scenario_path(fleet: FleetConfig, source: Path) -> Path:
    name = fleet.scenario or "default"
    candidate = Path(name)
    if candidate.suffix in (".yaml", ".yml"):
        return candidate if candidate.is_absolute() else (source.parent / candidate)
    path = SCENARIOS / f"{name}.yaml"
    if not path.exists():
        known = ", ".join(sorted(p.stem for p in SCENARIOS.glob("*.yaml")))
        raise ConfigError(source, "scenario", f"no scenario named {name!r}", f"use one of {known}")
    return path


def robot_configs(
    fleet: FleetConfig,
    endpoints: dict[tuple[str, str], str],
    scenario: dict[str, Any],
    *,
    reference: bool = False,
    router: str | None = None,
) -> dict[str, RobotConfig]:
    """Each robot's effective config: ``auto`` devices, datum, start pose, Zenoh endpoints
    (with ``router``, the router's endpoint: a client of it); with ``reference``, it
    builds the centralized reference's input while it runs (``logging.reference_inputs``;
    not for ``lio_sam``, which the reference cannot run)."""
    sim_endpoint = _sim_endpoint(endpoints)
    ports = {r.id: free_port() for r in fleet.robots} if router is None else {}
    starts = {r["id"]: r["start"] for r in scenario["robots"]}
    datum = scenario.get("datum") or {}
    out = {}
    for robot in fleet.robots:
        devices = robot.devices.model_dump()
        for kind, url in devices.items():
            if url == "auto":
                found = endpoints.get((robot.id, _device_name(kind)))
                if found is None:
                    raise SimError(f"{robot.id}: the scenario gives it no {kind} device")
                devices[kind] = found
        start = starts.get(robot.id, {})
        slam = robot.slam.model_dump()
        slam.setdefault("datum", None)
        slam["datum"] = slam["datum"] or datum or None
        if slam.get("initial_pose") is None and start:
            slam["initial_pose"] = (start.get("x", 0.0), start.get("y", 0.0), start.get("yaw", 0.0))
        data = robot.model_dump(mode="json")
        targets = {r.id: set(r.tracking.targets) for r in fleet.robots}
        for n in data["neighbours"]:
            if not n.get("common_targets"):
                n["common_targets"] = sorted(targets[robot.id] & targets[n["id"]])
        tap = reference and can_build(robot.slam.engine)
        data.update(
            devices=devices,
            slam=slam,
            logging={**data["logging"], "reference_inputs": tap},
            zenoh=_zenoh_section(robot, sim_endpoint, ports, router),
        )
        out[robot.id] = RobotConfig.model_validate(data)
    return out


def _zenoh_section(
    robot: RobotConfig, sim_endpoint: str, ports: dict[str, int], router: str | None
) -> dict[str, Any]:
    """A robot's Zenoh session in the emulation: a client of ``router``; else a peer
    listening on its own port and connecting to sim_hw and to its neighbours of smaller
    id (each link is made once)."""
    if router is not None:
        return {"mode": "client", "listen": [], "connect": [router],
                "lease_ms": robot.zenoh.lease_ms}  # fmt: skip
    neighbours = [f"tcp/127.0.0.1:{ports[n.id]}" for n in robot.neighbours if n.id < robot.id]
    return {"mode": "peer", "listen": [f"tcp/127.0.0.1:{ports[robot.id]}"],
            "connect": [sim_endpoint, *neighbours], "lease_ms": robot.zenoh.lease_ms}  # fmt: skip


def _sim_endpoint(endpoints: dict[tuple[str, str], str]) -> str:
    """sim_hw's Zenoh endpoint (where its clock is published)."""
    return endpoints[("*", "clock")].split("connect=", 1)[1]


def _start_router(
    listen: str, sim_endpoint: str, run_dir: Path, logs: list[IO[str]]
) -> subprocess.Popen[str]:
    """``field router`` on ``listen``, connected to sim_hw; returns once it listens
    (its output: ``<run>/router.log``)."""
    log_path = run_dir / "router.log"
    log = log_path.open("w")
    logs.append(log)
    cmd = [sys.executable, "-m", "field.cli", "router", "--listen", listen,
           "--connect", sim_endpoint]  # fmt: skip
    proc = subprocess.Popen(
        cmd, stdout=log, stderr=subprocess.STDOUT, text=True, cwd=ROOT,
        env={**os.environ, "PYTHONUNBUFFERED": "1"}, start_new_session=True,
    )  # fmt: skip
    deadline = time.monotonic() + 30.0
    while "listening on" not in log_path.read_text():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            proc.wait()
            raise SimError(f"field router did not start: {log_path.read_text()[-500:]}")
        time.sleep(0.05)
    return proc


def _device_name(kind: str) -> str:
    return {"detections": "detector"}.get(kind, kind)


def _read_endpoints(
    proc: subprocess.Popen[str], timeout: float, procs: SimProcesses
) -> dict[tuple[str, str], str]:
    """sim_hw's device URLs, read from its output until it holds (or runs); its
    duration goes into ``procs``."""
    endpoints: dict[tuple[str, str], str] = {}
    deadline = time.monotonic() + timeout
    assert proc.stdout is not None
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            raise SimError(f"sim_hw exited early (code {proc.poll()})")
        line = line.rstrip()
        if line.endswith(": holding") or line.endswith(": running"):
            return endpoints
        if scenario := SCENARIO_LINE.match(line):
            procs.duration_s = float(scenario.group(1))
            continue
        m = ENDPOINT.match(line)
        if m:
            endpoints[(m.group(1), m.group(2))] = m.group(3)
    raise SimError(f"sim_hw printed no endpoints within {timeout} s")


def launch(
    fleet_path: Path,
    run_dir: Path,
    *,
    speed: float | None,
    duration: float | None,
    sim_nice: int = SIM_HW_NICE,
    reference: bool = False,
) -> tuple[SimProcesses, FleetConfig]:
    """Start sim_hw (holding time) and every robot process; returns when all are up
    (``reference``: see :func:`robot_configs`)."""
    fleet = load_fleet_config(fleet_path)
    scenario_file = scenario_path(fleet, fleet_path)
    scenario = yaml.safe_load(scenario_file.read_text())
    run_dir.mkdir(parents=True, exist_ok=True)
    logs: list[IO[str]] = []
    nice = shutil.which("nice")
    args = [
        *([nice, "-n", str(sim_nice)] if nice and sim_nice else []),
        sys.executable,
        "-m",
        "sim_hw",
        str(scenario_file),
        "--hold",
        "--linger",
        "--progress",
        "--truth",
        str(run_dir / "truth.jsonl"),
    ]
    if speed is not None or fleet.speed is not None:
        args += ["--speed", str(speed if speed is not None else fleet.speed)]
    if duration is not None or fleet.duration_s is not None:
        args += ["--duration", str(duration if duration is not None else fleet.duration_s)]
    sim = subprocess.Popen(
        args,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=ROOT,
        start_new_session=True,
    )
    procs = SimProcesses(sim, {}, logs)
    try:
        endpoints = _read_endpoints(sim, 60.0, procs)
        router = None
        if fleet.router:
            router = f"tcp/127.0.0.1:{free_port()}"
            procs.router = _start_router(router, _sim_endpoint(endpoints), run_dir, logs)
        configs = robot_configs(fleet, endpoints, scenario, reference=reference, router=router)
        for robot_id, config in configs.items():
            robot_dir = run_dir / robot_id
            robot_dir.mkdir(exist_ok=True)
            dump(config, robot_dir / "launch.yaml")
            log = (robot_dir / "process.log").open("w")
            logs.append(log)
            procs.robots[robot_id] = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "field.cli",
                    "run",
                    str(robot_dir / "launch.yaml"),
                    "--run-dir",
                    str(robot_dir),
                ],
                stdout=log,
                stderr=subprocess.STDOUT,
                text=True,
                cwd=ROOT,
                env={**os.environ, "PYTHONUNBUFFERED": "1"},
                start_new_session=True,
            )
    except BaseException:
        procs.terminate(5.0)
        raise
    return procs, fleet
