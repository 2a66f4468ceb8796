"""sim_hw for one robot of the default scenario (the robot processes of test_bridges.py)."""

from __future__ import annotations

from pathlib import Path

import yaml

from sim_hw.runner import Runner
from sim_hw.scenario import DEFAULT_SCENARIO, load_scenario


def one_robot_runner(run_dir: Path, robot: str, duration_s: float = 120.0) -> tuple[Runner, dict]:
    """A ``Runner`` (not started) of the default scenario with ``robot`` only, and that
    scenario (written to ``run_dir/scenario.yaml``)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    scenario = yaml.safe_load(Path(DEFAULT_SCENARIO).read_text())
    scenario["robots"] = [r for r in scenario["robots"] if r["id"] == robot]
    for key, value in scenario.items():  # e.g. gps_outages of the other robot
        if isinstance(value, list) and value and isinstance(value[0], dict) and "robot" in value[0]:
            scenario[key] = [v for v in value if v["robot"] == robot]
    (run_dir / "scenario.yaml").write_text(yaml.safe_dump(scenario))
    return Runner(load_scenario(run_dir / "scenario.yaml"), duration_s=duration_s), scenario
