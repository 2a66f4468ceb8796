"""Robot side of ``test_bridges.py``: sim_hw in-process (husky2 of the default scenario
only) and ``field.run.start_robot`` with ``bridge.ros2`` on, until stdin closes.

Prints one JSON summary (cmd_vel forwarding and ROS 2 detection counts, sink errors, node
error). Target ``t9`` is tracked but not in the scenario: only the probe's ROS 2
detections see it.
Usage: bridges_robot_proc.py RUN_DIR ROS2_NAMESPACE
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import yaml

from field.config import FleetConfig, RobotConfig
from field.run import start_robot
from field.sim import robot_configs
from sim_hw.runner import Runner
from sim_hw.scenario import DEFAULT_SCENARIO, load_scenario

ROBOT = "husky2"


def main() -> None:
    run_dir, namespace = Path(sys.argv[1]), sys.argv[2]
    run_dir.mkdir(parents=True, exist_ok=True)
    scenario = yaml.safe_load(Path(DEFAULT_SCENARIO).read_text())
    scenario["robots"] = [r for r in scenario["robots"] if r["id"] == ROBOT]
    for key, value in scenario.items():  # e.g. gps_outages of the other robot
        if isinstance(value, list) and value and isinstance(value[0], dict) and "robot" in value[0]:
            scenario[key] = [v for v in value if v["robot"] == ROBOT]
    (run_dir / "scenario.yaml").write_text(yaml.safe_dump(scenario))
    runner = Runner(load_scenario(run_dir / "scenario.yaml"), duration_s=120.0)
    try:
        endpoints = {(e.robot, e.device): e.url for e in runner.start()}
        robot = RobotConfig.model_validate(
            {
                "id": ROBOT, "clock": "sim",
                "devices": {"base": "auto", "autopilot": "auto", "detections": "auto"},
                "slam": {"engine": "wheel_gps"},
                "tracking": {"targets": ["t1", "t2", "t4", "t5", "t9"], "dt_s": 0.5},
                "bridge": {"ros2": True, "ros2_namespace": namespace},
            }
        )  # fmt: skip
        config = robot_configs(FleetConfig(robots=[robot]), endpoints, scenario)[ROBOT]
        run = start_robot(config, run_dir / ROBOT)
        try:
            sys.stdin.read()  # the test closes stdin when the probe is done
        finally:
            commands, detections = run.bridges.commands, run.bridges.detections
            run.close()
        summary = {
            "forwarded": dict(commands.counts) if commands is not None else None,
            "detections": dict(detections.counts) if detections is not None else None,
            "sink_errors": dict(run.outputs.sink_errors),
            "node_error": repr(run.node.error) if run.node.error else None,
            "shutdown_problems": run.node.shutdown_problems,
        }
    finally:
        runner.close()
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
