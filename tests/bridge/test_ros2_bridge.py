"""ROS 2 bridge over real rclpy/FastRTPS (ros-zenoh-integration.md §5.1).

Two processes on one machine (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, a domain id
unique to this run): the bridge publishing canned outputs, and an independent plain-rclpy
probe that checks them and sends cmd_vel and detections (valid and invalid) back.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

HERE = Path(__file__).parent
ROOT = HERE.parent.parent
NS = f"husky{os.getpid()}"  # unique: other runs may share the domain id


def _last_json(text: str) -> dict[str, Any]:
    return json.loads(text.strip().splitlines()[-1])  # type: ignore[no-any-return]


@pytest.fixture(scope="module")
def exchange() -> Iterator[tuple[dict[str, Any], dict[str, Any]]]:
    env = dict(os.environ)
    env.update(
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        ROS_DOMAIN_ID=str(1 + os.getpid() % 100),
        PYTHONPATH=str(ROOT),
    )
    env.pop("ROS_LOCALHOST_ONLY", None)
    bridge = subprocess.Popen(
        [sys.executable, str(HERE / "ros2_bridge_proc.py"), NS], env=env,
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        probe = subprocess.run(
            [sys.executable, str(HERE / "ros2_probe_proc.py"), NS],
            env=env, capture_output=True, text=True, timeout=60,
        )  # fmt: skip
    finally:
        out, err = bridge.communicate(input="", timeout=30)
    assert probe.returncode == 0, f"probe failed: {probe.stderr}"
    assert bridge.returncode == 0, f"bridge failed: {err}"
    assert "Traceback" not in err, f"bridge printed an exception: {err}"
    yield (
        json.loads(probe.stdout.strip().splitlines()[-1]),
        json.loads(out.strip().splitlines()[-1]),
    )


def test_slam_pose_with_covariance(exchange: tuple[dict[str, Any], dict[str, Any]]) -> None:
    probe, _ = exchange
    pose = probe["pose"]
    assert pose is not None, "no slam/odometry received: DDS discovery failed on loopback"
    assert (pose["frame"], pose["child"]) == ("map", "base_link")
    cov = np.array(pose["cov"]).reshape(6, 6)
    np.testing.assert_allclose(cov[:2, :2], [[0.5, 0.1], [0.1, 0.8]])
    assert cov[2, 2] == cov[5, 5] == 1e6 and pose["stamp"] >= 1000.0


def test_targets_as_odometry(exchange: tuple[dict[str, Any], dict[str, Any]]) -> None:
    probe, _ = exchange
    t1 = probe["targets"]["t1"]
    assert t1["frame"] == "map" and t1["pos"] == [5.0, 6.0] and t1["vel"] == [0.5, -0.5]
    np.testing.assert_allclose(np.array(t1["pose_cov"]).reshape(6, 6)[:2, :2], [[1, 0.3], [0.3, 2]])
    np.testing.assert_allclose(np.array(t1["twist_cov"]).reshape(6, 6)[:2, :2], np.diag([0.1, 0.2]))
    assert set(probe["targets"]) == {"t1", "t2"}


def test_covariance_ellipses(exchange: tuple[dict[str, Any], dict[str, Any]]) -> None:
    probe, _ = exchange
    markers = {m["id"]: m for m in probe["markers"]}
    values, vectors = np.linalg.eigh([[1.0, 0.3], [0.3, 2.0]])
    major, minor = (2 * math.sqrt(5.991 * v) for v in values[::-1])
    np.testing.assert_allclose(markers[0]["scale"], [major, minor], rtol=1e-9)
    yaw = markers[0]["yaw"]
    axis = np.array([math.cos(yaw), math.sin(yaw)])
    assert abs(abs(axis @ vectors[:, 1]) - 1.0) < 1e-9  # major axis along the eigenvector
    np.testing.assert_allclose(markers[1]["scale"], [2 * math.sqrt(5.991)] * 2)


def test_diagnostics(exchange: tuple[dict[str, Any], dict[str, Any]]) -> None:
    probe, summary = exchange
    diag = probe["diagnostics"]
    assert diag[f"{NS}/slam"]["level"] == 0 and diag[f"{NS}/slam"]["values"]["keyframes"] == "12"
    bridge_status = diag[f"{NS}/ros2_bridge"]
    if not summary["tf_available"]:  # no tf2_msgs wheel: said loudly, as a warning
        assert bridge_status["level"] == 1 and "tf not published" in bridge_status["message"]


def test_inputs_validated_and_handed_on(exchange: tuple[dict[str, Any], dict[str, Any]]) -> None:
    probe, summary = exchange
    assert probe["inputs_sent"]
    assert summary["commands"] == [[0.5, 0.1]]
    (det,) = summary["detections"]
    assert det["target"] == "t1" and det["z"] == [-3.0, -4.0] and det["stamp"] == 1000.5
    np.testing.assert_allclose(det["R"], [[0.2, 0.05], [0.05, 0.3]])
    rejected = summary["rejected"]
    assert rejected["cmd_vel: non-finite"] == 1
    assert sum(v for k, v in rejected.items() if k.startswith("detections")) == 3
    assert any("is not 'base_link_enu'" in k for k in rejected)
    assert any("positive definite" in k for k in rejected)
