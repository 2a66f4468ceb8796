"""ROS 1 side of ``test_bridges.py``: ``slam.engine: lio_sam`` from a launch config against
the LIO-SAM double (tests/bridge) on the roscore of ``ROS_MASTER_URI``.

Prints one JSON object. Needs tests/bridge on PYTHONPATH (the double's scenario helpers).
"""

from __future__ import annotations

import json
import os

import numpy as np
from lio_sam_scenario import drive, truth, wait_for  # enables ROS 1 (tests/bridge)

from field.bridges import BridgeError, _planar_covariance, ros1_shutdown
from field.config import RobotConfig
from field.engines import make_slam_engine

T0 = 100.0


def config(namespace: str, timeout: float) -> RobotConfig:
    return RobotConfig.model_validate(
        {
            "id": "husky1",
            "slam": {
                "engine": "lio_sam",
                "datum": {"latitude_deg": 45.0, "longitude_deg": 7.0, "altitude_m": 200.0},
                "params": {"namespace": namespace, "connect_timeout_s": timeout},
            },
            "tracking": {"targets": ["t1"]},
            "bridge": {"ros1": True, "ros1_master_uri": os.environ["ROS_MASTER_URI"]},
        }
    )


def main() -> None:
    c = config("husky1", 15.0)
    engine = make_slam_engine(c.slam, bridge=c.bridge, robot_id=c.id)
    out: dict = {"engine": type(engine).__name__, "connected": engine.connected()}  # type: ignore[attr-defined]
    drive(engine, T0, T0 + 2.0, with_gps=False)  # type: ignore[arg-type]
    wait_for(engine, T0 + 1.6)  # type: ignore[arg-type]
    pose = engine.pose(T0 + 1.55)
    out["pose_error_m"] = float(np.linalg.norm(pose.position - truth(T0 + 1.55)))
    cov = _planar_covariance(engine, T0 + 1.5)
    out["planar_covariance"] = cov.tolist() if cov is not None else None
    out["health"] = engine.health()
    engine.close()  # type: ignore[attr-defined]
    missing = config("nobody", 0.5)
    try:
        make_slam_engine(missing.slam, bridge=missing.bridge, robot_id=missing.id)
        out["not_running"] = "no error"
    except BridgeError as err:
        out["not_running"] = str(err)
    ros1_shutdown()
    print(json.dumps(out))


if __name__ == "__main__":
    main()
