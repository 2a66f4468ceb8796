"""End to end: one robot is killed mid-run and restarted (issue 5, "Field runtime").

Real processes on real transports: ``python -m sim_hw --hold --linger --truth`` and
one ``field run`` process per robot (``field.sim.launch``). At sim time ``KILL_AT``
husky2 gets SIGKILL (no graceful shutdown, its liveliness token vanishes with its
Zenoh session); it is started again from the same launch config in a fresh run
directory (a new process, so a new epoch). From the logs:

- the survivor (husky1) saw the peer go (``peer_lost`` in its diagnostics), kept
  closing fusion rounds and estimating its targets while alone, and journalled the
  neighbour's restart with the new epoch;
- its link to husky2 is HS-CI afterwards (``FusionAgent``: a missed round, a lost
  ack or the restart degrade an HS-CF link; nothing brings HS-CF back within an
  epoch), the restarted robot's link degraded too, and no frame of the old epoch
  reached the survivor's estimator after the new epoch appeared;
- no double counting: the restarted robot's common-target NEES vs truth is within a
  generous bound, and the survivor's NEES after the restart is not inflated relative
  to before the kill;
- ``field replay`` of the survivor's run directory is identical to the live run.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh

from drivers.zenoh_config import zenoh_config
from estimation.fusion.messages import FusionMessage
from estimation.fusion.wire import decode
from field.clock import SimClockFollower
from field.config import load_robot_config
from field.journal import FRAME, RESTART
from field.recorder import read_log, read_metadata
from field.sim import DEFAULT_FLEET, ROOT, SimProcesses, launch
from field.summary import load_truth

SURVIVOR, VICTIM, REBORN = "husky1", "husky2", "husky2_restarted"
COMMON = ("t1", "t2", "t5")
DURATION = 22.0  # sim seconds (speed 1); a restart takes a few seconds to come up
KILL_AT = 8.0
RESTART_AT = 9.5
#: 4-D NEES: the mean is 4 for a consistent filter; one run, loosely bounded
NEES_BOUND = 15.0
#: the restarted robot's first estimates are excluded from its NEES bound: its SLAM
#: starts from the launch config's ``initial_pose`` (the scenario start), metres from
#: where the robot really is after driving, until GPS and the survivor's HS-CI
#: message pull it in (observed: NEES 20-70 for the first round, ~2-5 after)
SETTLE_S = 1.0

pytestmark = pytest.mark.timeout(150)


def _diagnostics(log: Path, robot: str) -> Iterator[tuple[float, str, str, dict[str, str]]]:
    """(stamp, component, message, values) of every health status a robot recorded."""
    for m in read_log(log, {f"/{robot}/diagnostics"}):
        for s in m.message.status:
            values = {kv.key: kv.value for kv in s.values}
            yield m.log_time, s.name.split("/", 1)[1], s.message, values


def _nees(log: Path, robot: str, truth: Path) -> list[tuple[float, str, float]]:
    """(stamp, target, NEES) of every common-target estimate in the truth's time span."""
    times, _, targets = load_truth(truth)
    out = []
    for m in read_log(log, {f"/{robot}/targets"}):
        msg, t = m.message, m.log_time
        if msg.target_id not in COMMON or not times[0] <= t <= times[-1]:
            continue
        truth_state = np.array(
            [np.interp(t, times, targets[msg.target_id][:, j]) for j in range(4)]
        )
        e = np.asarray(msg.state) - truth_state
        cov = np.asarray(msg.covariance).reshape(4, 4)
        out.append((t, msg.target_id, float(e @ np.linalg.solve(cov, e))))
    return out


def _journal_frames(log: Path, robot: str) -> list[tuple[str, Any]]:
    """The survivor's estimator inputs from the neighbour, in consumption order:
    ("frame", decoded frame) and ("restart", new epoch)."""
    out: list[tuple[str, Any]] = []
    for m in read_log(log, {f"/{robot}/journal"}, file_order=True):
        e = m.message
        if e.kind == FRAME:
            out.append(("frame", decode(bytes(e.data))))
        elif e.kind == RESTART:
            out.append(("restart", int(e.index)))
    return out


def _wait_sim_time(clock: SimClockFollower, t: float, procs: SimProcesses) -> None:
    deadline = time.monotonic() + 3 * t + 30
    while clock.now() < t:
        assert time.monotonic() < deadline, f"sim time stuck at {clock.now():.2f} s"
        for name, proc in procs.robots.items():
            assert proc.poll() is None or name == VICTIM, f"{name} exited ({proc.returncode})"
        time.sleep(0.05)


def _start_robot(run_dir: Path, config: Path, name: str, procs: SimProcesses) -> None:
    """One more ``field run`` process, like ``field.sim.launch`` starts them."""
    robot_dir = run_dir / name
    robot_dir.mkdir()
    log = (robot_dir / "process.log").open("w")
    procs.logs.append(log)
    procs.robots[name] = subprocess.Popen(
        [sys.executable, "-m", "field.cli", "run", str(config), "--run-dir", str(robot_dir)],
        stdout=log,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=ROOT,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
        start_new_session=True,
    )


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = tmp_path_factory.mktemp("restart") / "run"
    procs, _fleet = launch(DEFAULT_FLEET, run, speed=1.0, duration=DURATION)
    sim_lines: list[str] = []
    finished = threading.Event()

    def drain() -> None:  # sim_hw's stdout is a pipe: keep reading so it never blocks
        for line in procs.sim.stdout or ():
            sim_lines.append(line.rstrip())
            if "devices stay up until SIGTERM" in line:
                finished.set()

    drainer = threading.Thread(target=drain, daemon=True)
    drainer.start()
    launch_config = run / VICTIM / "launch.yaml"
    session: Any = None
    clock: SimClockFollower | None = None
    codes: dict[str, int] = {}
    try:
        sim_endpoint = load_robot_config(launch_config).zenoh.connect[0]
        session = zenoh.open(zenoh_config(connect=[sim_endpoint]))
        clock = SimClockFollower(session)
        _wait_sim_time(clock, KILL_AT, procs)
        os.killpg(procs.robots[VICTIM].pid, signal.SIGKILL)
        killed_at = clock.now()
        _wait_sim_time(clock, RESTART_AT, procs)
        _start_robot(run, launch_config, REBORN, procs)
        restarted_at = clock.now()
        assert finished.wait(DURATION * 3), "\n".join(sim_lines[-20:])
        events = {"killed_at": killed_at, "restarted_at": restarted_at}
        (run / "events.json").write_text(json.dumps(events))
    finally:
        if clock is not None:
            clock.close()
        if session is not None:
            session.close()
        codes = procs.terminate(20.0)  # SIGTERM the robots, then sim_hw
        for proc in (*procs.robots.values(), procs.sim):  # belt and braces: no leaks
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        drainer.join(5.0)
    logs = {name: (run / name / "process.log").read_text()[-2000:] for name in procs.robots}
    assert codes[VICTIM] == -signal.SIGKILL, codes
    assert codes[SURVIVOR] == 0 and codes[REBORN] == 0 and codes["sim_hw"] == 0, (codes, logs)
    return run


def test_survivor_sees_the_loss_and_keeps_tracking(run_dir: Path) -> None:
    events = json.loads((run_dir / "events.json").read_text())
    killed, restarted = events["killed_at"], events["restarted_at"]
    log = run_dir / SURVIVOR / "run.mcap"
    lost = [
        t
        for t, comp, _msg, v in _diagnostics(log, SURVIVOR)
        if comp == f"link/{VICTIM}" and v.get("reason") == "peer_lost"
    ]
    assert lost and killed <= lost[0] < killed + 3.0, (killed, lost)
    # alone, it still closes a round every fusion period and estimates every target
    stamps = sorted({m.log_time for m in read_log(log, {f"/{SURVIVOR}/targets"})})
    alone = [t for t in stamps if killed + 1.0 <= t <= restarted]
    assert len(alone) >= int(restarted - killed - 1.0) * 2 - 1, (killed, restarted, alone)
    # a round that waited out its ack timeout may close after the next detections were
    # processed: its estimate then carries their (later) stamp; never more than one period
    assert max(np.diff(stamps)) <= 2 * 0.5 + 1e-6
    assert stamps[-1] >= DURATION - 2.0


def test_links_degrade_and_the_old_epoch_is_never_fused_again(run_dir: Path) -> None:
    log = run_dir / SURVIVOR / "run.mcap"
    new_epoch = int(read_metadata(run_dir / REBORN / "run.mcap")["run"]["epoch"])
    inputs = _journal_frames(log, SURVIVOR)
    restarts = [i for i, (kind, value) in enumerate(inputs) if kind == "restart"]
    assert len(restarts) == 1 and inputs[restarts[0]][1] == new_epoch, restarts
    before = [f for kind, f in inputs[: restarts[0]] if kind == "frame"]
    after = [f for kind, f in inputs[restarts[0] + 1 :] if kind == "frame"]
    # the killed robot's own log is unfinished (SIGKILL): its epoch is what it sent
    old_epochs = {f.epoch for f in before if isinstance(f, FusionMessage)}
    assert len(old_epochs) == 1, old_epochs
    assert old_epochs.pop() < new_epoch
    assert after and all(f.epoch == new_epoch for f in after if isinstance(f, FusionMessage))
    # the survivor's link ends in HS-CI for a reason the fusion agent gives
    link = [(t, v) for t, comp, _m, v in _diagnostics(log, SURVIVOR) if comp == f"link/{VICTIM}"]
    rules = [(t, v) for t, v in link if "rule" in v]
    assert rules[-1][1]["rule"] == "hs_ci", rules[-1]
    reason = rules[-1][1]["reason"]
    assert reason.startswith(
        ("neighbour restarted", "message for the round at", "no acknowledgement for seq")
    ), reason
    # the restarted robot came up HS-CF and was brought to HS-CI by the survivor
    reborn = [
        v
        for _t, comp, _m, v in _diagnostics(run_dir / REBORN / "run.mcap", VICTIM)
        if comp == f"link/{SURVIVOR}" and "rule" in v
    ]
    assert reborn[0]["rule"] == "hs_cf" and reborn[-1]["rule"] == "hs_ci", (reborn[0], reborn[-1])


def test_no_double_counting_after_the_restart(run_dir: Path) -> None:
    events = json.loads((run_dir / "events.json").read_text())
    killed, restarted = events["killed_at"], events["restarted_at"]
    truth = run_dir / "truth.jsonl"
    reborn = _nees(run_dir / REBORN / "run.mcap", VICTIM, truth)
    first = min(t for t, _, _ in reborn)  # the restarted robot's first estimate
    settled = [n for t, _, n in reborn if t >= first + SETTLE_S]
    assert len(settled) >= 3 * len(COMMON), reborn
    assert np.mean(settled) < NEES_BOUND, reborn
    survivor = _nees(run_dir / SURVIVOR / "run.mcap", SURVIVOR, truth)
    before = [n for t, _, n in survivor if 2.0 <= t < killed]
    after = [n for t, _, n in survivor if t > first + 1.0]
    assert len(before) >= 3 * len(COMMON) and len(after) >= 3 * len(COMMON)
    mean_before, mean_after = float(np.mean(before)), float(np.mean(after))
    assert mean_after < max(2.0 * mean_before, 0.5 * NEES_BOUND), (mean_before, mean_after)
    assert first > restarted - 1e-6


def test_replay_of_the_survivor_is_identical(run_dir: Path, tmp_path: Path) -> None:
    report = tmp_path / "replay.json"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "field.cli",
            "replay",
            str(run_dir / SURVIVOR),
            "--json",
            str(report),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    result = json.loads(report.read_text())
    assert result["identical"] and result["estimates"] == result["recorded"] > 0, result
