"""ROS 1 side of ``test_bridges.py``: a robot run with ``slam.engine: lio_sam``.

sim_hw in-process (husky1 of the default scenario only: base, autopilot, lidar,
detector), ``field.run.start_robot`` with ``slam.engine: lio_sam`` and ``bridge.ros1``
against the LIO-SAM double of tests/bridge (started by the test) on the roscore of
``ROS_MASTER_URI``, driving a circle (``SPEED``, ``TURN``) until sim time ``T_END``: the
double "scan matches" against its landmark set, not the hall, so here its keyframes come
from the turns (every 0.2 rad). First, a config naming a namespace where no LIO-SAM runs
must fail with ``BridgeError``.
Prints one JSON summary. Usage: bridges_lio_sam_proc.py RUN_DIR
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np
from bridges_sim import one_robot_runner

from field.bridges import BridgeError
from field.config import RobotConfig
from field.engines import make_slam_engine
from field.fleet_config import FleetConfig
from field.run import start_robot
from field.sim import robot_configs

ROBOT = "husky1"
T_END, SPEED, TURN = 12.0, 0.5, 0.3
MASTER = os.environ["ROS_MASTER_URI"]
SLAM = {
    "engine": "lio_sam",
    "params": {"namespace": ROBOT, "connect_timeout_s": 20.0, "max_extrapolation_s": 2.0},
}


def not_running() -> str:
    """``make_slam_engine`` for a namespace without LIO-SAM: the error it gives."""
    config = RobotConfig.model_validate(
        {
            "id": ROBOT,
            "slam": {
                "engine": "lio_sam",
                "datum": {"latitude_deg": 45.0, "longitude_deg": 7.0},
                "params": {"namespace": "nobody", "connect_timeout_s": 0.5},
            },
            "tracking": {"targets": ["t1"]},
            "bridge": {"ros1": True, "ros1_master_uri": MASTER},
        }
    )
    try:
        make_slam_engine(config.slam, bridge=config.bridge, robot_id=config.id)
    except BridgeError as err:
        return str(err)
    return "no error"


def main() -> None:
    run_dir = Path(sys.argv[1])
    out: dict = {"not_running": not_running()}
    runner, scenario = one_robot_runner(run_dir, ROBOT)
    try:
        endpoints = {(e.robot, e.device): e.url for e in runner.start()}
        robot = RobotConfig.model_validate(
            {
                "id": ROBOT, "clock": "sim",
                "devices": {"base": "auto", "autopilot": "auto", "lidar": "auto",
                            "detections": "auto"},
                "slam": SLAM,
                "tracking": {"targets": ["t1", "t2", "t5"], "dt_s": 0.5},
                "bridge": {"ros1": True, "ros1_master_uri": MASTER},
                "drive": [{"t": 0.0, "v": 0.0, "omega": 0.0},
                          {"t": 1.0, "v": SPEED, "omega": TURN}],
            }
        )  # fmt: skip
        config = robot_configs(FleetConfig(robots=[robot]), endpoints, scenario)[ROBOT]
        run = start_robot(config, run_dir / ROBOT)
        engine = run.node.estimator.slam
        out["engine"], out["connected"] = type(engine).__name__, engine.connected()  # type: ignore[attr-defined]
        deadline = time.monotonic() + 60.0
        while run.clock.now() < T_END and time.monotonic() < deadline and not run.node.wait(0.2):
            pass
        out["sim_s"] = run.clock.now()
        run.close()
        lio_sam = run.bridges.lio_sam
        out["lio_sam"] = dict(lio_sam.counts) if lio_sam is not None else None
        out["health"] = engine.health()
        out["horizon"] = engine.horizon()
        out["estimator"] = dict(run.node.estimator.counts)
        last = engine.trajectory()[-1].stamp if engine.trajectory() else None
        out["marginal_at_last_keyframe"] = (
            np.linalg.inv(engine.pose_marginal([last]).information).tolist() if last else None
        )
        out["sink_errors"] = dict(run.outputs.sink_errors)
        out["node_error"] = repr(run.node.error) if run.node.error else None
    finally:
        runner.close()
    print(json.dumps(out))


if __name__ == "__main__":
    main()
