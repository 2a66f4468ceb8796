"""Copies of the default emulated fleet with changed settings, for the field benchmarks."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
FLEET = ROOT / "launch_configs" / "sim_default.yaml"
SCENARIO = ROOT / "sim_hw" / "scenarios" / "default.yaml"


def fleet_copy(
    path: Path,
    *,
    robot_sections: dict[str, dict[str, Any]] | None = None,
    detector_latency_s: float = 0.0,
) -> Path:
    """Write the default fleet to ``path`` with ``robot_sections`` merged into every
    robot's config sections (e.g. ``{"runtime": {"estimator_realtime": 10}}``) and, for
    a non-zero ``detector_latency_s``, on a copy of its scenario (``<path stem>-
    scenario.yaml`` next to it) whose detectors take that long; returns ``path``."""
    fleet = yaml.safe_load(FLEET.read_text())
    for robot in fleet["robots"]:
        for name, values in (robot_sections or {}).items():
            robot[name] = {**robot.get(name, {}), **values}
    if detector_latency_s:
        scenario = yaml.safe_load(SCENARIO.read_text())
        for robot in scenario["robots"]:
            detector = robot.get("devices", {}).get("detector")
            if detector is not None:
                detector["latency_s"] = detector_latency_s
        scenario_file = path.with_name(f"{path.stem}-scenario.yaml")
        scenario_file.write_text(yaml.safe_dump(scenario))
        fleet["scenario"] = str(scenario_file.resolve())
    path.write_text(yaml.safe_dump(fleet, sort_keys=False))
    return path
