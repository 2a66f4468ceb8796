"""``Ros1Outputs`` checked by an independent ROS 1 tool: Debian's ``rostopic echo``
(system Python, no ``bridge`` code) against a real roscore."""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

HERE = Path(__file__).parent
NS = "husky1"
TOPICS = (f"/{NS}/slam/odometry", f"/{NS}/targets/estimates", f"/{NS}/targets/markers",
          "/tf", "/diagnostics", f"/{NS}/slam/path")  # fmt: skip


def _echo(env: dict[str, str], topic: str) -> dict[str, Any]:
    exe = shutil.which("rostopic")
    assert exe, "rostopic not found: install Debian's ros-core (bash scripts/system-deps.sh)"
    done = subprocess.run(
        [exe, "echo", "-n", "1", topic], env=env, capture_output=True, text=True,
        timeout=30,
    )  # fmt: skip
    assert done.returncode == 0, f"rostopic echo {topic} failed: {done.stderr}"
    return yaml.safe_load(done.stdout.split("\n---")[0])  # type: ignore[no-any-return]


@pytest.fixture(scope="module")
def echoed(ros1_env: dict[str, str]) -> Iterator[dict[str, dict[str, Any]]]:
    proc = subprocess.Popen(
        [sys.executable, str(HERE / "ros1_outputs_proc.py"), NS], env=ros1_env,
        stdin=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        with ThreadPoolExecutor(len(TOPICS)) as pool:
            got = dict(zip(TOPICS, pool.map(lambda t: _echo(ros1_env, t), TOPICS), strict=True))
    finally:
        _, err = proc.communicate(input="", timeout=20)
    assert proc.returncode == 0 and "Traceback" not in err, err
    yield got


def _yaw(q: dict[str, float]) -> float:
    return 2 * math.atan2(q["z"], q["w"])


def test_pose_and_tf_chain(echoed: dict[str, dict[str, Any]]) -> None:
    odom = echoed[f"/{NS}/slam/odometry"]
    assert odom["header"]["frame_id"] == "map" and odom["child_frame_id"] == "base_link"
    cov = np.array(odom["pose"]["covariance"]).reshape(6, 6)
    np.testing.assert_allclose(cov[:2, :2], np.diag([0.4, 0.9]))
    tf = {(t["header"]["frame_id"], t["child_frame_id"]): t["transform"]
          for t in echoed["/tf"]["transforms"]}  # fmt: skip
    map_odom, odom_base = tf[("map", "odom")], tf[("odom", "base_link")]
    # Composing map -> odom -> base_link must give the SLAM pose (10, 5, yaw 0.5).
    yaw = _yaw(map_odom["rotation"])
    t = map_odom["translation"]
    p = odom_base["translation"]
    x = t["x"] + math.cos(yaw) * p["x"] - math.sin(yaw) * p["y"]
    y = t["y"] + math.sin(yaw) * p["x"] + math.cos(yaw) * p["y"]
    np.testing.assert_allclose([x, y, yaw + _yaw(odom_base["rotation"])], [10, 5, 0.5], atol=1e-9)


def test_targets_markers_diagnostics_path(echoed: dict[str, dict[str, Any]]) -> None:
    target = echoed[f"/{NS}/targets/estimates"]
    assert target["child_frame_id"] == "t1" and target["pose"]["pose"]["position"]["x"] == 5.0
    assert target["twist"]["twist"]["linear"]["y"] == -0.5
    np.testing.assert_allclose(np.array(target["pose"]["covariance"]).reshape(6, 6)[:2, :2],
                               [[1.0, 0.3], [0.3, 2.0]])  # fmt: skip
    (marker,) = echoed[f"/{NS}/targets/markers"]["markers"]
    values = np.linalg.eigvalsh([[1.0, 0.3], [0.3, 2.0]])
    assert marker["scale"]["x"] == pytest.approx(2 * math.sqrt(5.991 * values[1]))
    (status,) = echoed["/diagnostics"]["status"]
    assert status["name"] == f"{NS}/slam" and status["level"] == 1
    assert {"key": "keyframes", "value": "3"} in status["values"]
    assert len(echoed[f"/{NS}/slam/path"]["poses"]) == 1
