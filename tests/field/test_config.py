"""Launch configs: the shipped files validate, bad files name file, key, problem and fix."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from field.config import (
    ConfigError,
    FusionRule,
    FusionSchedule,
    RobotConfig,
    dump,
    load_robot_config,
)
from field.fleet_config import FleetConfig, load_fleet_config
from field.topology import edges_on_cycles, is_tree

CONFIGS = Path(__file__).resolve().parents[2] / "launch_configs"


@pytest.mark.parametrize("name", ["husky1.yaml", "husky2.yaml"])
def test_robot_configs_validate(name: str) -> None:
    config = load_robot_config(CONFIGS / name)
    assert isinstance(config, RobotConfig)
    assert config.devices.base == "socketcan:can0"
    assert config.runtime.estimator_realtime == 10  # the deployed latency (README)
    assert config.runtime.zenoh_realtime == 11  # above the estimator: receives meanwhile
    assert config.runtime.node_realtime == 9  # below it: no GIL holder starves


@pytest.mark.parametrize("name", ["sim_default.yaml", "sim_cycle3.yaml"])
def test_fleet_configs_validate(name: str) -> None:
    fleet = load_fleet_config(CONFIGS / name)
    assert isinstance(fleet, FleetConfig)
    engines = {r.slam.engine for r in fleet.robots}
    assert len(engines) >= 2, "the emulated fleets must be heterogeneous"


def test_cycle_config_uses_ci_on_every_link() -> None:
    fleet = load_fleet_config(CONFIGS / "sim_cycle3.yaml")
    assert not is_tree(fleet.links())
    assert all(n.rule is FusionRule.HS_CI for r in fleet.robots for n in r.neighbours)


def test_effective_config_round_trips(tmp_path: Path) -> None:
    config = load_robot_config(CONFIGS / "husky1.yaml")
    dump(config, tmp_path / "effective.yaml")
    again = load_robot_config(tmp_path / "effective.yaml")
    assert again == config
    assert "process_noise" in (tmp_path / "effective.yaml").read_text()


def _write(tmp_path: Path, data: object) -> Path:
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _good() -> dict:
    return yaml.safe_load((CONFIGS / "husky1.yaml").read_text())


@pytest.mark.parametrize(
    ("mutate", "key", "fix_words"),
    [
        (lambda d: d["slam"].update(engine="orb"), "slam.engine", "lidar_inertial"),
        (lambda d: d.update(neighbors=[]), "neighbors", "did you mean 'neighbours'"),
        (lambda d: d["tracking"].pop("targets"), "tracking.targets", "add this key"),
        (lambda d: d["tracking"].update(dt_s=-1), "tracking.dt_s", "larger value"),
        (lambda d: d.update(id="1husky"), "id", "starting with a letter"),
        (
            lambda d: d.update(runtime={"gil_switch_interval_s": 0.5}),
            "runtime.gil_switch_interval_s",
            "smaller value",
        ),
        (lambda d: d["neighbours"].append({"id": "husky1"}), "<top level>", "remove it"),
        (
            lambda d: d["neighbours"][0].update(common_targets=["t9"]),
            "<top level>",
            "add them to tracking.targets",
        ),
        (
            lambda d: (d.update(clock="system"), d["devices"].update(base="auto")),
            "<top level>",
            "clock: sim",
        ),
        (lambda d: d.update(zenoh={"mode": "client"}), "zenoh", "router's endpoint"),
        (
            lambda d: d.update(
                zenoh={"mode": "client", "listen": ["tcp/0.0.0.0:7447"], "connect": ["tcp/r:7447"]}
            ),
            "zenoh",
            "remove zenoh.listen",
        ),
    ],
)
def test_bad_robot_config_names_file_key_and_fix(tmp_path: Path, mutate, key, fix_words) -> None:
    data = _good()
    mutate(data)
    path = _write(tmp_path, data)
    with pytest.raises(ConfigError) as info:
        load_robot_config(path)
    err = info.value
    assert err.file == str(path)
    assert err.key == key
    assert fix_words in err.fix or fix_words in err.problem
    assert str(path) in str(err) and "Fix:" in str(err)


def test_unreadable_and_invalid_yaml(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_robot_config(tmp_path / "missing.yaml")
    bad = tmp_path / "broken.yaml"
    bad.write_text("id: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_robot_config(bad)


def test_hs_cf_on_a_cycle_is_rejected(tmp_path: Path) -> None:
    data = yaml.safe_load((CONFIGS / "sim_cycle3.yaml").read_text())
    for robot in data["robots"]:
        if robot["id"] in ("husky1", "husky2"):
            for n in robot["neighbours"]:
                if n["id"] in ("husky1", "husky2"):
                    n["rule"] = "hs_cf"
    with pytest.raises(ConfigError) as info:
        load_fleet_config(_write(tmp_path, data))
    assert "cycle" in info.value.problem and "hs_ci" in info.value.fix


def test_one_way_link_is_rejected(tmp_path: Path) -> None:
    data = yaml.safe_load((CONFIGS / "sim_default.yaml").read_text())
    data["robots"][1]["neighbours"] = []
    with pytest.raises(ConfigError, match="one-way"):
        load_fleet_config(_write(tmp_path, data))


def test_edges_on_cycles() -> None:
    chain = [("a", "b"), ("b", "c")]
    assert edges_on_cycles(chain) == set()
    triangle_with_tail = [("a", "b"), ("b", "c"), ("c", "a"), ("c", "d")]
    assert edges_on_cycles(triangle_with_tail) == {("a", "b"), ("b", "c"), ("a", "c")}


def test_a_round_waits_longest_for_a_channel_filter_link() -> None:
    schedule = FusionSchedule(ack_timeout_s=0.4, cf_timeout_s=3.0)
    both = {"a", "b"}
    assert schedule.wait_s({}, both) == 0.0  # nothing awaited: close now
    assert schedule.wait_s({"a": "hs_ci"}, both) == 0.4
    assert schedule.wait_s({"a": "hs_ci", "b": "hs_cf"}, both) == 3.0
    # a neighbour whose liveliness is gone is not waited for, whatever its rule
    assert schedule.wait_s({"a": "hs_ci", "b": "hs_cf"}, {"a"}) == 0.4
    assert schedule.wait_s({"b": "hs_cf"}, {"a"}) == 0.0
    assert FusionSchedule().cf_timeout_s > FusionSchedule().period_s
