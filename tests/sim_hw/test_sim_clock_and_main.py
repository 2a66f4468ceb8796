"""SimClock pacing and publication; ``python -m sim_hw`` end to end on loopback.

Timing is checked loosely (a loaded 2-core machine): the clock must never run
ahead of ``speed`` and must not be grossly slower.
"""

from __future__ import annotations

import itertools
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml
import zenoh

from drivers.detections import DetectionBus
from drivers.zenoh_config import zenoh_config
from sim_hw.clock import ClockDecodeError, SimClock, decode_clock, encode_clock
from sim_hw.scenario import DEFAULT_SCENARIO

ROOT = Path(__file__).resolve().parents[2]


def test_clock_codec_round_trip_and_rejects() -> None:
    assert decode_clock(encode_clock(12.25, 4.0)) == 12.25
    for bad in (b"x", b'{"version":2,"stamp":1}', b'{"version":1,"stamp":"1"}',
                b'{"version":1,"stamp":NaN}'):
        with pytest.raises(ClockDecodeError):
            decode_clock(bad)


@pytest.mark.parametrize("speed", [5.0, 20.0])
def test_speed_factor_is_honoured_loosely(speed: float) -> None:
    published: list[bytes] = []
    clock = SimClock(speed, publish=published.append, publish_period_s=0.05)
    assert clock.achieved_speed is None and clock.wall_elapsed_s == 0.0
    start = time.monotonic()
    while clock.now() < 1.0 - 1e-9:
        clock.advance(0.01)
    wall = time.monotonic() - start
    assert wall >= 1.0 / speed * 0.95  # never ahead of the requested pace
    assert wall < 1.0 / speed * 4 + 0.2  # not grossly behind
    # what sim_hw reports at the end: the pace really run, from the first tick
    assert 0.0 < clock.wall_elapsed_s <= wall
    assert clock.achieved_speed == pytest.approx(1.0 / clock.wall_elapsed_s)
    assert speed / 4 - 0.2 < clock.achieved_speed <= speed * 1.06
    stamps = [decode_clock(p) for p in published]
    assert len(stamps) == pytest.approx(20, abs=1) and stamps == sorted(stamps)


def test_as_fast_as_possible_and_stop_interrupts_waits() -> None:
    fast = SimClock(0.0)
    start = time.monotonic()
    for _ in range(1000):
        fast.advance(0.01)
    assert time.monotonic() - start < 1.0 and fast.now() == pytest.approx(10.0)
    stop = threading.Event()
    slow = SimClock(0.01, stop_event=stop)  # one tick would take 100 s
    threading.Timer(0.2, stop.set).start()
    start = time.monotonic()
    slow.advance(1.0)
    assert time.monotonic() - start < 5.0


def _scenario(tmp_path: Path, lidar: bool) -> Path:
    data = yaml.safe_load(DEFAULT_SCENARIO.read_text())
    if not lidar:
        for robot in data["robots"]:
            robot["devices"].pop("lidar", None)
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _start(scenario: Path, *args: str) -> tuple[subprocess.Popen[str], dict[str, str]]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim_hw", str(scenario), *args],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip
    assert proc.stdout is not None
    endpoints = {}
    for line in proc.stdout:
        if line.strip() == "sim_hw: running":
            return proc, endpoints
        if m := re.match(r"sim_hw: (\S+)\s+(\S+)\s+(\S+)$", line.strip()):
            endpoints[f"{m[1]}/{m[2]}"] = m[3]
    proc.kill()
    raise AssertionError(f"sim_hw did not start: {proc.communicate()}")


def _stop(proc: subprocess.Popen[str]) -> str:
    proc.send_signal(signal.SIGTERM)
    try:
        out, err = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise AssertionError("sim_hw did not stop within 10 s of SIGTERM") from None
    assert proc.returncode == 0, err
    return out


def test_python_m_sim_hw_prints_endpoints_and_stops_on_sigterm(tmp_path: Path) -> None:
    proc, endpoints = _start(_scenario(tmp_path, lidar=True), "--speed", "1")
    try:
        expected = {"*/clock", "husky1/base", "husky1/autopilot", "husky1/lidar",
                    "husky1/detector", "husky2/autopilot",
                    "husky2/base", "husky2/detector"}
        assert expected <= set(endpoints)
        assert endpoints["husky1/base"].startswith("remote:127.0.0.1:")
        assert endpoints["husky1/lidar"].startswith("udp://127.0.0.1:")
        assert endpoints["husky2/autopilot"].startswith("tcp:127.0.0.1:")
        with DetectionBus(endpoints["husky1/detector"]) as bus:
            det = bus.recv(timeout=5.0)
        assert det is not None and det.target_id.startswith("t")
    finally:
        out = _stop(proc) if proc.poll() is None else proc.communicate()[0]
    assert "SIGTERM, stopping" in out and "stopped at sim time" in out


def test_sim_clock_on_zenoh_follows_speed(tmp_path: Path) -> None:
    proc, endpoints = _start(_scenario(tmp_path, lidar=False), "--speed", "4")
    samples: queue.Queue[tuple[float, float]] = queue.Queue()
    try:
        connect = endpoints["*/clock"].split("connect=")[1]
        with zenoh.open(zenoh_config(connect=[connect])) as session:
            sub = session.declare_subscriber(
                "sim/clock",
                lambda s: samples.put((time.monotonic(), decode_clock(s.payload.to_bytes()))),
            )
            time.sleep(1.5)
            sub.undeclare()
    finally:
        _stop(proc)
    got = list(samples.queue)
    assert len(got) > 20
    (w0, s0), (w1, s1) = got[0], got[-1]
    ratio = (s1 - s0) / (w1 - w0)
    assert 1.5 < ratio < 4.6, ratio
    assert all(b[1] > a[1] for a, b in itertools.pairwise(got))


def test_bad_scenario_exits_2_with_the_file_named(tmp_path: Path) -> None:
    path = tmp_path / "broken.yaml"
    path.write_text("name: x\nrobots: []\n")
    result = subprocess.run([sys.executable, "-m", "sim_hw", str(path)], cwd=ROOT,
                            capture_output=True, text=True, timeout=30)
    assert result.returncode == 2
    assert "broken.yaml: key 'robots'" in result.stderr and "Fix:" in result.stderr


def test_the_finish_line_says_how_fast_sim_time_ran(tmp_path: Path) -> None:
    proc, _ = _start(_scenario(tmp_path, lidar=False), "--speed", "2", "--duration", "0.6",
                     "--linger")
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        m = re.match(r"sim_hw: finished at sim time 0\.600 s in ([0-9.]+) s of wall time "
                     r"\(([0-9.]+)x of 2x asked\)(.*); devices stay up until SIGTERM$",
                     line.strip())
        assert m, line
        pace = float(m[2])  # printed to 0.01x: the call-out decides on the unrounded pace
        assert 0.25 <= float(m[1]) < 5.0 and pace <= 2.1
        if abs(pace - 0.9 * 2) > 0.006:
            assert ("could not keep up" in m[3]) == (pace < 0.9 * 2)
    finally:
        out = _stop(proc) if proc.poll() is None else proc.communicate()[0]
    assert "stopped at sim time 0.600 s" in out


def test_progress_lines_follow_sim_time(tmp_path: Path) -> None:
    proc, _ = _start(_scenario(tmp_path, lidar=False), "--speed", "2", "--duration", "7",
                     "--progress")  # fmt: skip (3.5 s of wall time: a line about every second)
    out = proc.communicate(timeout=60)[0] if proc.wait(60) == 0 else _stop(proc)
    times = [float(t) for t in re.findall(r"^sim_hw: sim time ([0-9.]+) s$", out, re.M)]
    assert len(times) >= 2 and times == sorted(set(times)) and 0.0 < times[-1] <= 7.0, out
    quiet, _ = _start(_scenario(tmp_path, lidar=False), "--speed", "2", "--duration", "2")
    assert "sim time" not in _stop(quiet).replace("stopped at sim time", "")  # opt-in


def test_a_pace_well_below_the_one_asked_is_called_out() -> None:
    from types import SimpleNamespace

    from sim_hw.__main__ import _pace

    def runner(speed: float, sim: float, wall: float) -> SimpleNamespace:
        clock = SimpleNamespace(achieved_speed=sim / wall, wall_elapsed_s=wall)
        return SimpleNamespace(clock=clock, speed=speed)

    assert _pace(runner(1.5, 120.0, 80.5)) == " in 80.5 s of wall time (1.49x of 1.5x asked)"
    slow = _pace(runner(1.5, 120.0, 115.0))
    assert slow.startswith(" in 115.0 s of wall time (1.04x of 1.5x asked) - ")
    assert "could not keep up" in slow
    assert _pace(runner(0.0, 120.0, 40.0)) == " in 40.0 s of wall time (3.00x, as fast as it could)"
    assert _pace(SimpleNamespace(clock=None, speed=1.5)) == ""
