"""The device process (field/device_host.py) against the emulated Husky hardware: real
CAN (python-can-remote), MAVLink 2 over UDP and VLP-16 datagrams from sim_hw, drivers in
a spawned child, values and raw frames through real pipes."""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from drivers.husky_health import BaseHealth
from estimation.types import ImuSample, LidarScan, WheelOdometry
from field.clock import SystemClock
from field.device_host import HOSTED, PROCESS_NAME, DeviceHost
from field.devices import DeviceError, replay_device
from field.inputs import MEASUREMENTS
from field.log_types import typestore
from field.proc_stats import child_role
from field.recorder import RAW_FRAME
from sim_hw.runner import Runner
from sim_hw.scenario import parse_scenario

SCENARIO = {
    "name": "device-host",
    "seed": 5,
    "duration_s": 600,
    "speed": 1.0,
    "robots": [{
        "id": "husky1",
        "start": {"x": 0.0, "y": 0.0, "yaw": 0.0},
        "devices": {
            "base": {"true_wheel_radius_m": 0.164, "slip": 0.0},
            "autopilot": {"gps": {"horizontal_std_m": 0.5, "vertical_std_m": 1.0}},
            "lidar": {"height_m": 0.6, "range_std_m": 0.01},
            "detector": None,
        },
    }],
}  # fmt: skip


@pytest.fixture(scope="module")
def endpoints() -> Iterator[dict[str, str]]:
    runner = Runner(parse_scenario(SCENARIO))
    urls = {e.device: e.url for e in runner.start()}
    try:
        yield {kind: urls[kind] for kind in HOSTED}
    finally:
        runner.close()


def _frames_and_sinks() -> tuple[dict[str, list[Any]], dict[str, Any]]:
    frames: dict[str, list[Any]] = {kind: [] for kind in HOSTED}
    sinks = {kind: (lambda c, s, cdr, k=kind: frames[k].append((c, s, cdr))) for kind in HOSTED}
    return frames, sinks


def _enough(values: dict[str, list[Any]]) -> bool:
    count = {k: sum(isinstance(v, t) for v in values[k]) for k, t in
             (("base", WheelOdometry), ("autopilot", ImuSample), ("lidar", LidarScan))}  # fmt: skip
    return count["base"] >= 10 and count["autopilot"] >= 20 and count["lidar"] >= 2


def _same(a: Any, b: Any) -> bool:
    """Field by field (the measurement types hold arrays and compare by identity)."""
    if type(a) is not type(b):
        return False
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if not (np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y):
            return False
    return True


def test_values_arrive_with_their_raw_frames_which_replay_to_the_same_values(endpoints) -> None:
    frames, sinks = _frames_and_sinks()
    drivers = DeviceHost.open(endpoints, SystemClock(), sinks, "husky1")
    values: dict[str, list[Any]] = {kind: [] for kind in HOSTED}
    try:
        assert set(drivers) == set(HOSTED)
        deadline = time.monotonic() + 60.0
        while not _enough(values):
            assert time.monotonic() < deadline, {k: len(v) for k, v in values.items()}
            for kind, driver in drivers.items():
                if (value := driver.recv(0.02)) is not None:
                    values[kind].append(value)
    finally:
        for driver in drivers.values():
            driver.close()
    store = typestore()
    for kind in HOSTED:
        recorded = []
        for channel, stamp, cdr in frames[kind]:
            msg = store.deserialize_cdr(cdr, RAW_FRAME)
            assert msg.device == f"{kind}/{channel}" and msg.stamp_s == stamp
            recorded.append((channel, stamp, bytes(msg.data)))
        replayed = []
        driver = replay_device(kind, recorded, "husky1")
        while (value := driver.recv(0.0)) is not None:
            replayed.append(value)
        live = [v for v in values[kind] if isinstance(v, MEASUREMENTS)]  # (health: timers)
        replayed = [v for v in replayed if isinstance(v, MEASUREMENTS)]
        # the live values are the replay's first ones, in order; the replay may decode more:
        # those the test left unread (a value comes with the frames of its recv, and one
        # MAVLink datagram holds several values) or that the child's driver still held
        assert 0 < len(live) <= len(replayed), kind
        assert all(_same(a, b) for a, b in zip(live, replayed[: len(live)], strict=True)), kind


def test_commands_and_health_are_answered_and_a_failing_command_raises(endpoints) -> None:
    drivers = DeviceHost.open({"base": endpoints["base"]}, SystemClock(), {}, "husky1")
    base = drivers["base"]
    try:
        base.command_velocity(0.2, 0.0)
        base.stop()
        health = base.health()
        assert isinstance(health, BaseHealth) and health.reason == "snapshot"
        with pytest.raises(DeviceError, match=r"base\.command_velocity.*finite"):
            base.command_velocity(float("nan"), 0.0)
        assert base.recv(2.0) is not None  # the device still runs
    finally:
        base.close()


def test_a_device_that_cannot_be_opened_fails_open_naming_it() -> None:
    with pytest.raises(DeviceError, match=r"cannot open lidar at 'ftp://x'.*not udp, pcap"):
        DeviceHost.open({"lidar": "ftp://x"}, SystemClock(), {}, "husky1")


def test_the_device_process_outlives_a_ctrl_c_and_its_death_is_a_node_error(endpoints) -> None:
    drivers = DeviceHost.open({"base": endpoints["base"]}, SystemClock(), {}, "husky1")
    base = drivers["base"]
    process = base._host._process
    assert child_role(process.pid) == "devices"
    os.kill(process.pid, signal.SIGINT)  # a Ctrl-C reaches the group: the node stops it
    time.sleep(0.5)
    assert process.is_alive() and base.recv(5.0) is not None
    os.kill(process.pid, signal.SIGKILL)
    process.join(10.0)
    with pytest.raises(DeviceError, match="stopped relaying"):
        while base.recv(1.0) is not None:
            pass
        raise AssertionError("recv timed out instead of seeing the process end")
    with pytest.raises(DeviceError, match="device process is gone"):
        base.command_velocity(0.1, 0.0)
    with pytest.raises(DeviceError):
        base.close()


NODE = textwrap.dedent("""
    import sys
    from field.clock import SystemClock
    from field.device_host import DeviceHost
    drivers = DeviceHost.open({"base": sys.argv[1]}, SystemClock(), {}, "husky1")
    print(drivers["base"]._host._process.pid, flush=True)
    drivers["base"].recv(30.0)
    sys.stdin.read()
""")


def test_the_device_process_ends_when_the_node_is_killed(endpoints) -> None:
    node = subprocess.Popen(
        [sys.executable, "-c", NODE, endpoints["base"]],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        child = int(node.stdout.readline())  # type: ignore[union-attr]
        assert Path(f"/proc/{child}/comm").read_text().strip() == PROCESS_NAME
        node.kill()
        node.wait(10.0)
        deadline = time.monotonic() + 10.0
        while os.path.exists(f"/proc/{child}") and _state(child) != "Z":
            assert time.monotonic() < deadline, "the device process outlived its node"
            time.sleep(0.05)
    finally:
        node.kill()
        node.wait(10.0)


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "gone"
