"""End to end: ``LioSamEngine`` (one process) <-> a LIO-SAM double (another) over a real
roscore (ros-zenoh-integration.md §2, §4; hardware-protocols.md §8).

The double checks the cloud layout, maps scans against a known landmark set, runs
LIO-SAM's keyframe graph and GPS gate independently of ``bridge.ros1`` and reports what
it did; the adapter's shadow graph must agree with it.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from lio_sam_world import CENTROID

HERE = Path(__file__).parent
NS = "husky1"


def _landmark_centroid() -> list[str]:
    return [repr(float(v)) for v in CENTROID]


@pytest.fixture(scope="module")
def run(ros1_env: dict[str, str]) -> Iterator[dict[str, Any]]:
    env = ros1_env
    double = subprocess.Popen(
        [sys.executable, str(HERE / "lio_sam_double_node.py"), NS, *_landmark_centroid()],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        result = subprocess.run(
            [sys.executable, str(HERE / "lio_sam_scenario.py"), NS],
            env=env, capture_output=True, text=True, timeout=60,
        )  # fmt: skip
    finally:
        double.terminate()
        double_log, _ = double.communicate(timeout=10)
    assert result.returncode == 0, f"scenario failed:\n{result.stderr}\ndouble:\n{double_log}"
    yield json.loads(result.stdout.strip().splitlines()[-1])


def test_cloud_layout_and_imu_accepted_by_lio_sam(run: dict[str, Any]) -> None:
    double, health = run["double"], run["health"]
    assert run["connected"]
    assert double["layout_errors"] == []
    assert double["clouds"] == health["scans_sent"] == 80
    assert health["points_dropped_nonfinite"] == 2 * 80  # NaN returns removed: is_dense holds
    assert double["imu_no_orientation"] == 0
    assert run["imu_no_orientation_used"] is False and health["imu_rejected_no_orientation"] == 1
    assert double["imu"] == health["imu_sent"] == 400


def test_pose_follows_lio_sam_odometry(run: dict[str, Any]) -> None:
    assert run["pose_error_m"] < 1e-3
    assert run["health"]["keyframes"] == run["double"]["keyframes"] >= 10
    assert run["undecodable"] == {} and run["health"]["odometry_out_of_order"] == 0
    # as far as LIO-SAM mapped, and at most max_extrapolation_s (1 s) past the last keyframe
    health = run["health"]
    assert run["horizon"] == min(run["last_keyframe"] + 1.0, health["mapped_until"])
    assert health["horizon"] == run["horizon"] and 107.5 < run["horizon"] < 108.0


def test_marginal_is_labelled_and_reflects_gauge(run: dict[str, Any]) -> None:
    assert "approximate" in run["metadata"]["covariance"]
    assert "no covariance" in run["metadata"]["covariance"]
    assert min(run["marginal_before"]) > 1e7  # before any GPS factor: ~1e8 m² (§1)
    assert max(run["marginal_after"]) < 10.0  # anchored by the accepted factors


def test_pose_factor_gating_reported(run: dict[str, Any]) -> None:
    rejections = run["rejections"]
    assert "rule 5" in rejections["noisy"][0]
    assert "rule 4" in rejections["stale"][0]
    assert "positive definite" in run["malformed"]
    health = run["health"]
    assert health["pose_factor_samples_sent"] == 6
    assert health["pose_factor_samples_rejected"] == 2
    assert health["pose_factor_factors_predicted"] == 1


def test_shadow_graph_agrees_with_lio_sam(run: dict[str, Any]) -> None:
    double = run["double"]
    accepted = [round(s, 3) for s, _, _ in double["gps_factors"]]
    predicted = [round(s, 3) for s, _ in run["shadow_gps_factors"]]
    assert predicted == accepted and len(accepted) >= 2
    first_source = run["shadow_gps_factors"][0][1]
    assert first_source == "pose_factor" and 103.6 <= accepted[0] <= 104.1
    np.testing.assert_allclose(
        [run["health"]["pose_variance_x_m2"], run["health"]["pose_variance_y_m2"]],
        double["pose_cov_xy"], rtol=1e-3,
    )  # fmt: skip
