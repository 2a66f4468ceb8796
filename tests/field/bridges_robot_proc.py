"""Robot side of ``test_bridges.py``: sim_hw in-process (husky2 of the default scenario
only) and ``field.run.start_robot`` with ``bridge.ros2`` (or ``bridge.ros1`` on the master
of ``ROS_MASTER_URI``) on, until stdin closes.

Prints one JSON summary (cmd_vel forwarding and bridge detection counts, sink errors, node
error). Target ``t9`` is tracked but not in the scenario: only the probe's ROS
detections see it.
Usage: bridges_robot_proc.py RUN_DIR NAMESPACE [ros2|ros1]
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from bridges_sim import one_robot_runner

from field.config import RobotConfig
from field.fleet_config import FleetConfig
from field.run import start_robot
from field.sim import robot_configs

ROBOT = "husky2"


def main() -> None:
    run_dir, namespace = Path(sys.argv[1]), sys.argv[2]
    ros = sys.argv[3] if len(sys.argv) > 3 else "ros2"
    bridge = (
        {"ros2": True, "ros2_namespace": namespace} if ros == "ros2"
        else {"ros1": True, "ros1_namespace": namespace,
              "ros1_master_uri": os.environ["ROS_MASTER_URI"]}
    )  # fmt: skip
    runner, scenario = one_robot_runner(run_dir, ROBOT)
    try:
        endpoints = {(e.robot, e.device): e.url for e in runner.start()}
        robot = RobotConfig.model_validate(
            {
                "id": ROBOT, "clock": "sim",
                "devices": {"base": "auto", "autopilot": "auto", "detections": "auto"},
                "slam": {"engine": "wheel_gps"},
                "tracking": {"targets": ["t1", "t2", "t4", "t5", "t9"], "dt_s": 0.5},
                "bridge": bridge,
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
