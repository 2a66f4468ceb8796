"""Detections of one stamp processed as a batch (TrackingModule.on_detections): one
SLAM marginal, the same belief as one at a time, atomic on a bad detection."""

from __future__ import annotations

import numpy as np
import pytest

from estimation.slam.linear import LandmarkSmoother
from estimation.testbed.world import LinearWorld, RobotSpec, TargetSpec, WorldConfig
from estimation.tracking import InvalidDetectionError, TrackingModule
from estimation.types import TargetDetection

TARGETS = [
    TargetSpec("T1", (3.0, 0.2, 1.0, 0.0), (0.1, 0.0), 0.4),
    TargetSpec("T2", (-2.0, 0.0, 2.0, 0.1), (0.0, 0.1), 0.3),
]
WORLD = LinearWorld(WorldConfig(seed=6, duration=6.0), [RobotSpec("r1", radius=5.0)], TARGETS)


class _Counting(LandmarkSmoother):
    marginals = 0

    def pose_marginal(self, stamps):  # type: ignore[no-untyped-def]
        self.marginals += 1
        return super().pose_marginal(stamps)


def _module() -> tuple[TrackingModule, _Counting]:
    slam = _Counting(WORLD.prior("r1"))
    t = TrackingModule("r1", slam, model=WORLD.model)
    for tid in ("T1", "T2"):
        t.add_target(tid, np.zeros(4), 25.0 * np.eye(4))
    for m in WORLD.stream("r1"):
        if not isinstance(m, TargetDetection):
            slam.ingest(m)
    return t, slam


def _burst() -> list[TargetDetection]:
    stamp = 2.0
    return [
        TargetDetection(stamp, "T1", np.array([1.0, -0.5]), 0.2 * np.eye(2)),
        TargetDetection(stamp, "T2", np.array([-0.3, 0.8]), 0.1 * np.eye(2)),
        TargetDetection(stamp, "T1", np.array([1.1, -0.4]), 0.3 * np.eye(2)),
    ]


def test_a_batch_asks_slam_once_and_equals_one_at_a_time() -> None:
    batch, slam_b = _module()
    single, slam_s = _module()
    batch.on_detections(_burst())
    for det in _burst():
        single.on_detection(det)
    assert slam_b.marginals == 1 and slam_s.marginals == 3
    np.testing.assert_allclose(
        batch.belief.information, single.belief.reorder(batch.belief.names).information,
        rtol=1e-9, atol=1e-9,
    )  # fmt: skip
    mean_b, cov_b = batch.target_estimate("T1")
    mean_s, cov_s = single.target_estimate("T1")
    np.testing.assert_allclose(mean_b, mean_s, atol=1e-9)
    np.testing.assert_allclose(cov_b, cov_s, atol=1e-9)


def test_a_bad_detection_rejects_the_batch_before_anything_changes() -> None:
    t, slam = _module()
    before = t.belief
    bad = TargetDetection(2.0, "T2", np.array([np.nan, 0.0]), np.eye(2))
    with pytest.raises(InvalidDetectionError):
        t.on_detections([*_burst()[:2], bad])
    with pytest.raises(InvalidDetectionError, match="one stamp"):
        t.on_detections([_burst()[0], TargetDetection(2.5, "T1", np.zeros(2), np.eye(2))])
    assert t.belief is before and slam.marginals == 0
