"""Scenario files: the default validates; bad files name the file, the key and the fix."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from sim_hw.scenario import DEFAULT_SCENARIO, ScenarioError, load_scenario


def _write(tmp_path: Path, data: object, name: str = "bad.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data) if not isinstance(data, str) else data)
    return path


def _default() -> dict:
    return yaml.safe_load(DEFAULT_SCENARIO.read_text())


def test_default_scenario_loads() -> None:
    scenario = load_scenario()
    assert [r.id for r in scenario.robots] == ["husky1", "husky2"]
    assert scenario.duration_s == 120
    assert scenario.robots[0].devices.lidar is not None


@pytest.mark.parametrize(
    ("edit", "key", "fix"),
    [
        (lambda d: d["robots"][0]["start"].pop("x"), "robots.0.start.x", "add this key"),
        (lambda d: d["robots"][1].update(devices={"lidr": {}}), "robots.1.devices.lidr",
         "correct its spelling"),
        (lambda d: d["target_model"].update(dt_s=-1), "target_model.dt_s", "larger value"),
        (lambda d: d["targets"][0].update(initial=[1, 2]), "targets.0.initial", "full list"),
        (lambda d: d["robots"][0]["devices"]["detector"].update(covariance=[[1, 2], [2, 1]]),
         "robots.0.devices.detector", "[[0.09, 0.0], [0.0, 0.09]]"),
        (lambda d: d["gps_outages"].append({"robot": "husky9", "start_s": 1, "end_s": 2}),
         "<top level>", "use one of ['husky1', 'husky2']"),
        (lambda d: d["targets"][1].update(id="t1"), "<top level>", "unique id"),
        (lambda d: d["world"]["boxes"][0].update(min=[0, 0, 5]), "world.boxes.0",
         "swap min and max"),
        (lambda d: d["targets"][0]["script"].reverse(), "targets.0", "order them by time"),
    ],
)
def test_bad_scenarios_name_file_key_and_fix(tmp_path: Path, edit, key: str, fix: str) -> None:
    data = _default()
    edit(data)
    path = _write(tmp_path, data)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    err = info.value
    assert err.file == str(path)
    assert err.key == key
    assert fix in err.fix and err.fix
    assert str(path) in str(err) and key in str(err) and "Fix:" in str(err)


def test_yaml_syntax_error_names_the_line(tmp_path: Path) -> None:
    path = _write(tmp_path, "name: x\nrobots: [\n  {id: a\n")
    with pytest.raises(ScenarioError, match=r"bad.yaml: key 'line \d+': not valid YAML"):
        load_scenario(path)


def test_missing_file_and_non_mapping(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="cannot read it"):
        load_scenario(tmp_path / "absent.yaml")
    with pytest.raises(ScenarioError, match="not a mapping"):
        load_scenario(_write(tmp_path, "- 1\n- 2\n"))
