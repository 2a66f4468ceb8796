"""Husky base driver in one process: python-can ``virtual`` bus, sim clock, stepped emulator."""

from __future__ import annotations

import itertools
import struct
from collections.abc import Iterator

import can
import pytest
from can_test_world import UnicycleWorld

from drivers.husky_base import (
    HuskyBase,
    HuskyBaseConfig,
    HuskyBusError,
    HuskyClosedError,
    HuskyConfigError,
    parse_url,
)
from drivers.husky_health import BaseHealth
from estimation.types import WheelOdometry
from sim_hw.lynx_emulator import LynxEmulator

_names = itertools.count()


@pytest.fixture
def rig() -> Iterator[tuple[UnicycleWorld, LynxEmulator, HuskyBase]]:
    channel = f"husky-unit-{next(_names)}"
    world = UnicycleWorld()
    emulator = LynxEmulator(world, world.robot_id, can.Bus(interface="virtual", channel=channel))
    driver = HuskyBase(f"virtual:{channel}", world.now, HuskyBaseConfig(stream_hz=0.0))
    yield world, emulator, driver
    driver.close()
    emulator.close()


def run(world: UnicycleWorld, emulator: LynxEmulator, driver: HuskyBase, seconds: float,
        command: tuple[float, float] | None = None) -> list[WheelOdometry | BaseHealth]:
    """Step sim time at 200 Hz; re-command every 50 ms when ``command`` is given."""
    values: list[WheelOdometry | BaseHealth] = []
    for _ in range(round(seconds / 0.005)):
        world.advance(world.t + 0.005)
        if command is not None and round(world.t / 0.005) % 10 == 0:
            driver.command_velocity(*command)
        emulator.step(world.t)
        while (value := driver.recv(0.0)) is not None:
            values.append(value)
    return values


def test_url_parsing() -> None:
    assert parse_url("socketcan:can0") == ("socketcan", "can0")
    assert parse_url("remote:127.0.0.1:5000") == ("remote", "127.0.0.1:5000")
    for bad in ("can0", ":can0", "socketcan:", "nosuchbus:can0"):
        with pytest.raises(HuskyConfigError):
            parse_url(bad)


def test_unreachable_bus_is_a_typed_error() -> None:
    with pytest.raises(HuskyBusError, match="cannot open"):
        HuskyBase("remote:127.0.0.1:1", lambda: 0.0)


def test_demands_are_clamped_and_signed_per_joint() -> None:
    listener = can.Bus(interface="virtual", channel="husky-unit-demand")
    try:
        with HuskyBase("virtual:husky-unit-demand", lambda: 0.0,
                       HuskyBaseConfig(stream_hz=0.0)) as driver:
            driver.command_velocity(5.0, 0.0)  # 30.8 rad/s asked, 12 allowed
            with pytest.raises(HuskyConfigError):
                driver.command_velocity(float("nan"), 0.0)
            frames = [listener.recv(1.0) for _ in range(4)]
        got = {m.arbitration_id: bytes(m.data) for m in frames if m is not None}
        assert got == {0x3035E5: bytes.fromhex("00004041"), 0x3035E6: bytes.fromhex("00004041"),
                       0x3035E7: bytes.fromhex("000040c1"), 0x3035E8: bytes.fromhex("000040c1")}
        final = [listener.recv(1.0) for _ in range(4)]  # close() sends one zero demand
        assert {bytes(m.data) for m in final if m is not None} == {bytes(4)}
    finally:
        listener.shutdown()


def test_closed_driver_raises(rig: tuple[UnicycleWorld, LynxEmulator, HuskyBase]) -> None:
    _, _, driver = rig
    driver.close()
    with pytest.raises(HuskyClosedError):
        driver.recv(0.0)
    with pytest.raises(HuskyClosedError):
        driver.command_velocity(0.1, 0.0)


def test_watchdog_on_sim_time(rig: tuple[UnicycleWorld, LynxEmulator, HuskyBase]) -> None:
    world, emulator, driver = rig
    run(world, emulator, driver, 0.5, command=(0.5, 0.0))
    assert min(world.wheels) > 2.5
    values = run(world, emulator, driver, 0.6)  # no stream thread: recv runs the watchdog
    events = [v.reason for v in values if isinstance(v, BaseHealth) and v.reason != "periodic"]
    assert events == ["watchdog"]
    assert max(abs(w) for w in world.wheels) < 0.05
    assert emulator.counters["command_timeouts"] == 0


def test_controller_flags_and_version_change(
    rig: tuple[UnicycleWorld, LynxEmulator, HuskyBase],
) -> None:
    world, emulator, driver = rig
    run(world, emulator, driver, 0.2)
    emulator.set_flags(104, warning=0x2, error=0x10)
    values = run(world, emulator, driver, 0.2)
    flagged = [v for v in values if isinstance(v, BaseHealth) and v.reason == "flags"]
    assert flagged and flagged[-1].joint(104).error_flags == 0x10
    assert not flagged[-1].ok
    assert driver.health().joint(104).warning_flags == 0x2
    # a different firmware version on 101 means the controller rebooted
    feeder = can.Bus(interface="virtual", channel=driver.url.split(":", 1)[1])
    try:
        feeder.send(can.Message(arbitration_id=0x3800E5, data=struct.pack("<BI", 0, 0x02000000)))
        values = run(world, emulator, driver, 0.1)
    finally:
        feeder.shutdown()
    resets = [v for v in values if isinstance(v, BaseHealth) and v.reason == "power_reset"]
    assert len(resets) >= 1 and resets[0].joint(101).power_resets >= 1
    assert all(j.motor_temp_c == pytest.approx(30.0, abs=1.0) for j in driver.health().joints)


def test_config_validation() -> None:
    with pytest.raises(HuskyConfigError):
        HuskyBaseConfig(feedback_hz=0.0)
    with pytest.raises(HuskyConfigError):
        HuskyBaseConfig(watchdog_timeout_s=-1.0)
