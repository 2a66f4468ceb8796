"""The scenario's ``faults:`` section: validation errors, and the rejections the drivers
count when ``Runner`` applies it (real python-can-remote bus, MAVLink TCP, lidar UDP)."""

from __future__ import annotations

import copy

import pytest

from drivers.autopilot import Autopilot
from drivers.husky_base import HuskyBase, HuskyBaseConfig
from drivers.velodyne import VelodyneDriver
from sim_hw.runner import Runner
from sim_hw.scenario import ScenarioError, parse_scenario
from sim_hw.scenario_faults import ScheduledFaults

SCENARIO = {
    "name": "faulty",
    "duration_s": 600,
    "robots": [{
        "id": "husky1",
        "start": {"x": 0.0, "y": 0.0},
        "devices": {"lidar": {}, "detector": None},
    }],
    "faults": [
        {"robot": "husky1", "device": "base", "events": [
            {"at_s": 3.2, "kind": "error_frame", "error_class": 0x20},
            {"at_s": 3.5, "kind": "power_reset", "joint": 102},
            {"at_s": 3.8, "kind": "error_frame", "error_class": 0x04}]},
        {"robot": "husky1", "device": "autopilot", "garbage_bytes_per_s": 20},
        {"robot": "husky1", "device": "lidar", "truncate": 0.05},
    ],
}  # fmt: skip


def with_fault(**entry: object) -> dict:
    data = copy.deepcopy(SCENARIO)
    data["faults"] = [entry]
    return data


@pytest.mark.parametrize(("entry", "key", "words"), [
    ({"robot": "nobody", "device": "lidar", "drop": 0.1}, "", "unknown robot 'nobody'"),
    ({"robot": "husky1", "device": "detector", "drop": 0.1}, "", "does not have"),
    ({"robot": "husky1", "device": "base", "drop": 0.1}, "faults.0", "no packet faults"),
    ({"robot": "husky1", "device": "lidar", "events": [{"at_s": 1, "kind": "silence",
                                                         "joint": 101}]}, "faults.0", "CAN"),
    ({"robot": "husky1", "device": "lidar", "garbage_bytes_per_s": 5}, "faults.0", "MAVLink"),
    ({"robot": "husky1", "device": "lidar", "drop": 1.5}, "faults.0.drop", "less than"),
    ({"robot": "husky1", "device": "base", "events": [{"at_s": 1, "kind": "power_reset"}]},
     "faults.0.events.0", "needs joint"),
])  # fmt: skip
def test_bad_fault_entries_name_the_key_and_the_fix(entry: dict, key: str, words: str) -> None:
    with pytest.raises(ScenarioError) as err:
        parse_scenario(with_fault(**entry), "faulty.yaml")
    assert words in str(err.value) and "Fix:" in str(err.value)
    assert err.value.file == "faulty.yaml" and err.value.key.startswith(key or "<top level>")


def test_faulty_scenario_gives_the_expected_rejections_at_the_drivers() -> None:
    runner = Runner(parse_scenario(SCENARIO))
    world = runner.world
    endpoints = {e.device: e.url for e in runner.start()}
    try:
        with VelodyneDriver(endpoints["lidar"], clock=world.now) as lidar:
            with HuskyBase(endpoints["base"], world.now, HuskyBaseConfig(stream_hz=0.0)) as base, \
                    Autopilot(endpoints["autopilot"], world.now) as autopilot:  # fmt: skip
                autopilot.wait_heartbeat(timeout=5.0)
                autopilot.request_message_rates({"HIGHRES_IMU": 50.0})
                # the faults are scheduled from 3.2 s on, leaving room for a loaded machine
                assert world.now() < 3.0, "set-up too slow for the scheduled faults"
                t_end = 4.5
                while world.now() < t_end:  # driving: a power reset shows as a travel jump
                    base.command_velocity(0.5, 0.0)
                    base.recv(0.005)
                    autopilot.recv(0.0)
                    lidar.recv(0.0)
                base_health, ap_health = base.health(), autopilot.health()
            runner.close()  # the lidar stops sending; drain the datagrams in flight
            while lidar.recv(0.1) is not None:
                pass
            lidar_health = lidar.health()
    finally:
        runner.close()
    assert runner.error is None
    devices = dict(runner._devices)
    assert isinstance(devices["husky1/base"], ScheduledFaults)
    assert devices["husky1/base"].fired == 3
    assert base_health.rejected.get("error_frame") == 2
    assert sum(base_health.error_classes.values()) == 2  # one class bit per frame
    assert base_health.joint(102).power_resets == 1
    assert ap_health.rejected.get("garbage", 0) > 0
    lidar_emulator = devices["husky1/lidar"]
    truncated = lidar_emulator.faults.counts["truncated"]  # type: ignore[attr-defined]
    assert truncated > 10
    # every truncated datagram that reached the driver was rejected; loopback UDP may
    # still drop a few when this loaded machine falls behind (never more than 5 %)
    assert 0.95 * truncated <= lidar_health.rejected["wrong_size"] <= truncated
