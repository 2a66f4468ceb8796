"""`field run`'s exit status says whether a restart can help, and the systemd unit in
deploy/systemd restarts exactly those: a device not there yet (3), a node that failed
while running (1); never a config a person has to fix (2)."""

from __future__ import annotations

import argparse
import configparser
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from field.commands import run as command
from field.run import SHUTDOWN_REPORT_S

ROOT = Path(__file__).resolve().parents[2]
UNIT = ROOT / "deploy" / "systemd" / "fieldstack@.service"
ROUTER_UNIT = ROOT / "deploy" / "systemd" / "fieldstack-router.service"


def _config(tmp_path: Path, **over: object) -> Path:
    config = yaml.safe_load((ROOT / "launch_configs" / "husky2.yaml").read_text())
    config.update(zenoh={"mode": "peer", "listen": ["tcp/127.0.0.1:0"], "connect": []})
    # the robot's SCHED_FIFO (runtime) needs a privilege a test run may lack
    config.update({"bridge": {}, "runtime": {}, "logging": {"run_dir": str(tmp_path / "logs")}})
    config.update(over)
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(config))
    return path


def _run(path: Path, tmp_path: Path) -> int:
    return command.run(argparse.Namespace(config=str(path), run_dir=str(tmp_path / "run")))


def test_a_device_that_cannot_be_opened_exits_3_naming_it(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    devices = {"base": "socketcan:nope0", "autopilot": None, "detections": None}
    assert _run(_config(tmp_path, devices=devices), tmp_path) == 3
    err = capsys.readouterr().err
    assert "cannot open base at 'socketcan:nope0'" in err, err


def test_a_bad_config_exits_2_naming_the_key(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    assert _run(_config(tmp_path, fusion={"period_s": -1}), tmp_path) == 2
    assert "fusion.period_s" in capsys.readouterr().err


def test_a_reference_input_of_a_lio_sam_robot_exits_2_naming_the_key(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    logging = {"run_dir": str(tmp_path / "logs"), "reference_inputs": True}
    path = _config(tmp_path, slam={"engine": "lio_sam"}, logging=logging)
    assert _run(path, tmp_path) == 2
    err = capsys.readouterr().err
    assert "logging.reference_inputs" in err and "lio_sam" in err, err
    assert not (tmp_path / "run" / "run.mcap").exists()  # refused before anything opened


def _unit() -> configparser.ConfigParser:
    unit = configparser.ConfigParser(strict=False, interpolation=None)
    unit.optionxform = str  # type: ignore[assignment,method-assign]  # keys keep their case
    unit.read(UNIT)
    return unit


def test_the_unit_restarts_what_a_restart_can_mend_and_stops_gracefully() -> None:
    service = _unit()["Service"]
    assert service["ExecStart"].split()[1:3] == ["run", "/etc/fieldstack/%i.yaml"]
    assert service["ExecStart"].split()[0].endswith("/.venv/bin/field")
    assert service["Restart"] == "on-failure"  # every failure but exit 2 (next line)
    assert service["RestartPreventExitStatus"].split() == ["2"]
    assert service["KillSignal"] == "SIGTERM"  # field run's graceful stop
    assert float(service["TimeoutStopSec"]) > SHUTDOWN_REPORT_S  # the stack dump comes first


def test_the_router_unit_runs_field_router_and_restarts_it_unless_misconfigured() -> None:
    unit = configparser.ConfigParser(strict=False, interpolation=None)
    unit.read(ROUTER_UNIT)
    service = unit["Service"]
    command_line = service["ExecStart"].split()
    assert command_line[0].endswith("/.venv/bin/field") and command_line[1] == "router"
    assert service["Restart"] == "on-failure"
    assert service["RestartPreventExitStatus"].split() == ["2"]  # a bad endpoint


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze")
@pytest.mark.parametrize(("unit", "instance_name"), [
    (UNIT, "fieldstack@husky1.service"), (ROUTER_UNIT, "fieldstack-router.service"),
])  # fmt: skip
def test_systemd_accepts_the_unit(tmp_path: Path, unit: Path, instance_name: str) -> None:
    """``systemd-analyze verify`` on (an instance of) the unit, with this checkout and this
    interpreter's ``field`` in place of /opt/fieldstack (it checks the command exists)."""
    text = unit.read_text().replace("/opt/fieldstack/.venv/bin", str(Path(sys.executable).parent))
    text = text.replace("/opt/fieldstack", str(ROOT))
    text = text.replace("User=fieldstack", "User=root").replace("Group=fieldstack", "Group=root")
    instance = tmp_path / instance_name
    instance.write_text(text)
    done = subprocess.run(
        ["systemd-analyze", "verify", "--man=no", str(instance)],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    problems = [line for line in done.stderr.splitlines() if str(instance) in line]
    assert done.returncode == 0 and not problems, done.stderr
