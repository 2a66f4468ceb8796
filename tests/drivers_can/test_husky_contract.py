"""Contract: Husky base driver (this process) <-> Lynx emulator (a subprocess) over a real
python-can-remote bus (reference/hardware-protocols.md sections 2 and 9.2).

The emulator process integrates a unicycle world from the wheel speeds its motors
produce; the tests compare the driver's WheelOdometry with that ground truth.
"""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from drivers.husky_base import HuskyBase, HuskyBaseConfig
from drivers.husky_health import BaseHealth
from estimation.types import WheelOdometry
from sim_hw.can_bus import RemoteCanServer

HERE = Path(__file__).parent
ROOT = HERE.parent.parent


class EmulatorProcess:
    def __init__(self, channel: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, str(HERE / "lynx_emulator_proc.py"), channel],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=ROOT,
        )
        assert json.loads(self._readline())["ready"]

    def _readline(self) -> str:
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        assert line, "emulator process exited"
        return line

    def call(self, command: str) -> dict:
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()
        reply = json.loads(self._readline())
        assert reply.get("ok", True), reply
        return reply

    def stop(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write("quit\n")
        self.proc.stdin.close()
        try:
            assert self.proc.wait(10) == 0
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
            assert self.proc.stdout is not None
            self.proc.stdout.close()


@pytest.fixture(scope="module")
def bench() -> Iterator[tuple[str, EmulatorProcess]]:
    with RemoteCanServer("husky-contract") as server:
        emulator = EmulatorProcess(server.channel)
        try:
            yield server.url, emulator
        finally:
            emulator.stop()


def open_driver(url: str, **overrides: float) -> HuskyBase:
    params = {"watchdog_timeout_s": 0.3, "stream_hz": 25.0, **overrides}
    return HuskyBase(url, time.monotonic, HuskyBaseConfig(**params))  # type: ignore[arg-type]


def collect(
    driver: HuskyBase, seconds: float, command: tuple[float, float] | None = None,
) -> list[WheelOdometry | BaseHealth]:
    """Receive for ``seconds``; re-command ``command`` every 50 ms when given."""
    values: list[WheelOdometry | BaseHealth] = []
    end = time.monotonic() + seconds
    next_cmd = 0.0
    while (now := time.monotonic()) < end:
        if command is not None and now >= next_cmd:
            driver.command_velocity(*command)
            next_cmd = now + 0.05
        value = driver.recv(0.02)
        if value is not None:
            values.append(value)
    return values


def odometry(values: list) -> list[WheelOdometry]:
    return [v for v in values if isinstance(v, WheelOdometry)]


def settle(driver: HuskyBase) -> WheelOdometry:
    """Stop the base, wait until odometry says it is still, return the last odometry."""
    for _ in range(40):
        odo = odometry(collect(driver, 0.1, command=(0.0, 0.0)))
        if odo and abs(odo[-1].v) < 1e-3 and abs(odo[-1].omega) < 1e-3:
            return odo[-1]
    raise AssertionError("base did not come to rest")


def assert_travel_matches(start: tuple[WheelOdometry, dict], end: tuple[WheelOdometry, dict],
                          tol_m: float) -> None:
    (odo0, truth0), (odo1, truth1) = start, end
    for side in ("left", "right"):
        measured = getattr(odo1, f"{side}_travel_m") - getattr(odo0, f"{side}_travel_m")
        true = truth1[f"{side}_travel"] - truth0[f"{side}_travel"]
        assert measured == pytest.approx(true, abs=tol_m), side


def test_commanded_motion_gives_consistent_odometry(bench: tuple[str, EmulatorProcess]) -> None:
    url, emulator = bench
    with open_driver(url) as driver:
        start = (settle(driver), emulator.call("truth"))
        odo = odometry(collect(driver, 1.2, command=(0.4, 0.3)))
        steady = odo[len(odo) // 2:]
        assert len(steady) > 10
        assert all(o.v == pytest.approx(0.4, abs=0.02) for o in steady)
        assert all(o.omega == pytest.approx(0.3, abs=0.02) for o in steady)
        assert all(b.stamp > a.stamp for a, b in itertools.pairwise(odo))
        end = (settle(driver), emulator.call("truth"))
        assert_travel_matches(start, end, tol_m=0.005)
        assert end[1]["distance"] - start[1]["distance"] > 0.3
        health = driver.health()
        assert health.ok and health.rejected == {}
        assert {j.version for j in health.joints} == {"1.4.2"}
        assert all(j.motor_temp_c is not None and j.voltage_v == pytest.approx(25.6)
                   for j in health.joints)


def test_malformed_frames_are_counted_and_skipped(bench: tuple[str, EmulatorProcess]) -> None:
    url, emulator = bench
    with open_driver(url) as driver:
        before = settle(driver)
        for command in ("wrong_dlc 3", "bad_index 2", "unknown_id 2", "error_frame 32"):
            emulator.call(command)
        odo = odometry(collect(driver, 0.4))
        health = driver.health()
        assert health.rejected == {"wrong_dlc": 3, "index_out_of_range": 2, "unknown_id": 2,
                                   "error_frame": 1}
        assert health.error_classes == {"no_ack": 1}
        assert not health.bus_off
        assert len(odo) > 10  # the good frames kept flowing
        # the injected frames carried travel 1e6: none of it reached the odometry
        assert all(abs(o.left_travel_m - before.left_travel_m) < 1e-3 for o in odo)
        assert all(abs(o.right_travel_m - before.right_travel_m) < 1e-3 for o in odo)


def test_bus_off_and_restart_are_reported(bench: tuple[str, EmulatorProcess]) -> None:
    url, emulator = bench
    with open_driver(url) as driver:
        emulator.call("error_frame 64")
        reasons = [v.reason for v in collect(driver, 0.2) if isinstance(v, BaseHealth)]
        assert "bus_off" in reasons and driver.health().bus_off
        emulator.call("error_frame 256")
        reasons = [v.reason for v in collect(driver, 0.2) if isinstance(v, BaseHealth)]
        assert "bus_restarted" in reasons and not driver.health().bus_off


def test_watchdog_stops_the_base(bench: tuple[str, EmulatorProcess]) -> None:
    url, emulator = bench
    with open_driver(url, watchdog_timeout_s=0.2) as driver:
        settle(driver)
        collect(driver, 0.5, command=(0.5, 0.0))
        moving = emulator.call("truth")
        assert min(moving["wheels"]) > 2.5
        values = collect(driver, 0.8)  # the caller goes quiet; the stream thread goes on
        stopped = emulator.call("truth")
        assert [v.reason for v in values if isinstance(v, BaseHealth)].count("watchdog") == 1
        assert driver.health().watchdog_tripped and driver.health().watchdog_stops == 1
        assert max(abs(w) for w in stopped["wheels"]) < 0.05
        assert set(stopped["demands"].values()) == {0.0}
        # the driver stopped the base with zero demands, not the emulator's own timeout
        assert stopped["counters"]["command_timeouts"] == moving["counters"]["command_timeouts"]
        assert stopped["counters"]["demands_received"] > moving["counters"]["demands_received"]
        assert not math.isnan(odometry(values)[-1].v)


def test_silent_controller_is_flagged_and_no_odometry_delivered(
    bench: tuple[str, EmulatorProcess],
) -> None:
    url, emulator = bench
    with open_driver(url) as driver:
        start = (settle(driver), emulator.call("truth"))
        collect(driver, 0.3, command=(0.3, 0.0))
        emulator.call("silence 103 0.5")
        values = collect(driver, 1.0, command=(0.3, 0.0))
        reasons = [(i, v) for i, v in enumerate(values) if isinstance(v, BaseHealth)]
        silent = [i for i, v in reasons if v.reason == "silent"]
        recovered = [i for i, v in reasons if v.reason == "recovered"]
        assert len(silent) == 1 and len(recovered) == 1 and silent[0] < recovered[0]
        flagged = values[silent[0]]
        assert isinstance(flagged, BaseHealth) and flagged.joint(103).silent
        assert not flagged.ok
        assert not any(isinstance(v, WheelOdometry) for v in values[silent[0]:recovered[0]])
        assert odometry(values[recovered[0]:])  # resumes once 103 reports again
        end = (settle(driver), emulator.call("truth"))
        assert_travel_matches(start, end, tol_m=0.01)


def test_power_reset_is_flagged_and_travel_stays_continuous(
    bench: tuple[str, EmulatorProcess],
) -> None:
    url, emulator = bench
    with open_driver(url) as driver:
        start = (settle(driver), emulator.call("truth"))
        collect(driver, 0.4, command=(0.4, 0.0))
        emulator.call("reset 102")
        values = collect(driver, 0.6, command=(0.4, 0.0))
        resets = [v for v in values if isinstance(v, BaseHealth) and v.reason == "power_reset"]
        assert len(resets) == 1 and resets[0].joint(102).power_resets == 1
        left = [o.left_travel_m for o in odometry(values)]
        assert all(b >= a - 1e-4 for a, b in itertools.pairwise(left))  # no jump back
        end = (settle(driver), emulator.call("truth"))
        assert_travel_matches(start, end, tol_m=0.01)
        assert emulator.call("truth")["counters"]["power_resets"] == 1
