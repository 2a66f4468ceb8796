"""Building the configured SLAM engine: parameters by name (nested ones as mappings), clear
errors for unknown ones, and the effective parameters a run directory records."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Optional

import pytest
import yaml

from field.config import ConfigError, SlamConfig, dump, load_robot_config
from field.engines import (
    _build,
    _engine_config,
    effective_slam_config,
    make_slam_engine,
    unrecorded_params,
)

CONFIGS = Path(__file__).resolve().parents[2] / "launch_configs"
DATUM = {"latitude_deg": 45.0, "longitude_deg": 7.0}


@pytest.mark.parametrize("name", ["husky1.yaml", "husky2.yaml"])
def test_effective_params_build_the_same_engine_and_survive_yaml(name: str, tmp_path) -> None:
    config = load_robot_config(CONFIGS / name)
    effective = effective_slam_config(config.slam)
    given = set(config.slam.params)
    assert given < set(effective.params)  # the defaults were filled in
    assert "window_s" in effective.params and "datum" not in effective.params
    # through the run directory's config.yaml and back
    dump(config.model_copy(update={"slam": effective}), tmp_path / "config.yaml")
    reloaded = load_robot_config(tmp_path / "config.yaml").slam
    assert reloaded.params == effective.params
    assert _engine_config(reloaded, "x", False)[0] == _engine_config(config.slam, "x", False)[0]
    assert effective_slam_config(reloaded).params == effective.params  # idempotent


def test_recorded_params_win_over_a_changed_default() -> None:
    """An engine built from a recorded config keeps the run's values, defaults aside."""
    slam = SlamConfig.model_validate({"engine": "wheel_gps", "datum": DATUM})
    recorded = effective_slam_config(slam).params
    recorded["window_s"] = None  # as a run before the sliding window had it
    recorded["noise"]["k_ds"] = 0.05
    old = SlamConfig.model_validate({"engine": "wheel_gps", "datum": DATUM, "params": recorded})
    built = _engine_config(old, "x", False)[0]
    assert built.window_s is None and built.noise.k_ds == 0.05
    assert built.initial_sigma == (0.1, 0.05) and isinstance(built.initial_sigma, tuple)
    make_slam_engine(old)


@pytest.mark.parametrize(
    ("engine", "params", "key"),
    [
        ("wheel_gps", {"window": 3.0}, "slam.params.window"),
        ("wheel_gps", {"noise": {"k_dss": 0.1}}, "slam.params.noise.k_dss"),
        ("lidar_inertial", {"imu": {"accel_nosie": 0.1}}, "slam.params.imu.accel_nosie"),
    ],
)
def test_unknown_parameter_named_with_its_path(engine: str, params: dict, key: str) -> None:
    slam = SlamConfig.model_validate({"engine": engine, "datum": DATUM, "params": params})
    with pytest.raises(ConfigError) as err:
        make_slam_engine(slam, "robot.yaml")
    assert err.value.key == key and "use one of" in str(err.value)
    with pytest.raises(ConfigError):
        effective_slam_config(slam, "robot.yaml")


def test_lio_sam_params_are_recorded_as_given() -> None:
    slam = SlamConfig.model_validate(
        {"engine": "lio_sam", "datum": DATUM, "params": {"anything": 1}}
    )
    assert effective_slam_config(slam) is slam
    assert yaml.safe_dump(slam.params)


@pytest.mark.parametrize(
    ("engine", "params", "fields"),
    [
        ("wheel_gps", {"initial_pose": [1.0, 2.0, 0.5]}, {"initial_pose": (1.0, 2.0, 0.5)}),
        ("lidar_inertial", {"initial_position": [1.0, 2.0, 0.0], "initial_yaw": 0.5},
         {"initial_position": (1.0, 2.0, 0.0), "initial_yaw": 0.5}),
    ],
)  # fmt: skip
def test_a_start_pose_given_as_params_is_recorded(engine: str, params: dict, fields: dict) -> None:
    """Only what ``slam.initial_pose`` sets is left out of the recorded parameters."""
    slam = SlamConfig.model_validate({"engine": engine, "datum": DATUM, "params": params})
    recorded = effective_slam_config(slam)
    rebuilt = _engine_config(recorded, "x", False)[0]
    assert {k: getattr(rebuilt, k) for k in fields} == fields
    posed = SlamConfig.model_validate(
        {"engine": engine, "datum": DATUM, "initial_pose": [1.0, 2.0, 0.5]}
    )
    assert not set(fields) & set(effective_slam_config(posed).params)


@dataclasses.dataclass(frozen=True)
class _Inner:
    a: float = 1.0


@dataclasses.dataclass(frozen=True)
class _Outer:
    inner: _Inner | None = None
    legacy: Optional[_Inner] = None  # noqa: UP045 (the other spelling of a union)
    pair: Optional[tuple[float, float]] = None  # noqa: UP045


def test_optional_nested_groups_and_tuples_are_rebuilt() -> None:
    built = _build(_Outer, {"inner": {"a": 2.0}, "legacy": {"a": 3.0}, "pair": [1, 2]}, {}, "x")
    assert built == _Outer(_Inner(2.0), _Inner(3.0), (1, 2))


def test_unrecorded_params_lists_dotted_paths() -> None:
    slam = SlamConfig.model_validate(
        {"engine": "wheel_gps", "datum": DATUM, "params": {"noise": {"k_ds": 0.05}}}
    )
    missing = unrecorded_params(slam)
    assert "window_s" in missing and "noise.k_lat" in missing and "noise.k_ds" not in missing
    assert "noise" not in missing
    assert unrecorded_params(effective_slam_config(slam)) == []


@pytest.mark.parametrize("name", ["husky1.yaml", "husky2.yaml"])
def test_the_reference_engine_keeps_every_node_and_registers_every_keyframe_itself(
    name: str,
) -> None:
    """The centralized reference runs a fresh engine with no job worker: an engine that
    deferred its keyframe registrations would never get them run, and the reference
    would lack every scan-matching factor (it did, until this test)."""
    config = load_robot_config(CONFIGS / name).slam
    config = config.model_copy(update={"datum": config.datum or DATUM})
    live = make_slam_engine(config)
    reference = make_slam_engine(config, full_history=True)
    assert reference.config.window_s is None  # type: ignore[attr-defined]
    assert reference.job_runner() is None
    if config.engine.value == "lidar_inertial":
        assert live.job_runner() is not None  # the node's worker runs the live ones
