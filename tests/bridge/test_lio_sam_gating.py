"""LIO-SAM's GPS gate and the shadow graph, without ROS (ros-zenoh-integration.md §2.3-2.5)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bridge.ros1.lio_sam_gating import GateParams, GpsGate, GpsSample, sample_rejection
from bridge.ros1.lio_sam_shadow import LioSamShadowGraph, pose3

FAR = (np.zeros(3), np.array([6.0, 0.0, 0.0]))  # first/last keyframes 6 m apart
UNANCHORED = (1e8, 1e8)


def sample(t: float, x: float, y: float = 0.0, var: float = 0.5) -> GpsSample:
    return GpsSample(t, np.array([x, y, 3.0]), np.array([var, var, 4.0]))


def test_rules_5_and_7_reject_samples_outright() -> None:
    params = GateParams()
    assert "rule 5" in (sample_rejection(sample(0, 10, var=2.5), params) or "")
    assert sample_rejection(sample(0, 10, var=2.0), params) is None  # threshold inclusive
    assert "rule 7" in (sample_rejection(sample(0, 0.0, 1e-7), params) or "")


def test_rules_1_to_3_leave_the_queue_alone() -> None:
    gate = GpsGate()
    assert gate.at_keyframe(1.0, *FAR, UNANCHORED, 0.0) is None  # rule 1: empty queue
    gate.push(sample(1.0, 10))
    near = (np.zeros(3), np.array([4.9, 0.0, 0.0]))
    assert gate.at_keyframe(1.0, *near, UNANCHORED, 0.0) is None  # rule 2
    assert gate.at_keyframe(1.0, *FAR, (24.9, 24.9), 0.0) is None  # rule 3
    assert len(gate.queue) == 1
    assert gate.at_keyframe(1.0, *FAR, (1.0, 25.0), 0.0) is not None  # y alone suffices


def test_rule_4_window_and_rules_6_8() -> None:
    gate = GpsGate()
    for s in (sample(0.7, 10), sample(0.95, 10.0, var=3.0), sample(1.1, 12), sample(1.3, 20)):
        gate.push(s)
    factor = gate.at_keyframe(1.0, *FAR, UNANCHORED, current_z=0.25)
    assert factor is not None and factor.stamp == 1.1  # 0.7 too old, 0.95 too noisy
    assert factor.position[2] == 0.25  # rule 6: z from the estimate
    np.testing.assert_array_equal(factor.variances, [1.0, 1.0, 1.0])  # floored at 1 m²
    assert [s.stamp for s in gate.queue] == [1.3]  # kept for a later scan
    reasons = [r for _, r in gate.discarded]
    assert any("rule 4" in r for r in reasons) and any("rule 5" in r for r in reasons)
    gate.push(sample(2.0, 15.0))  # 3 m from the previous factor
    assert gate.at_keyframe(2.0, *FAR, UNANCHORED, 0.25) is None
    assert "rule 8" in gate.discarded[-1][1]


def _drive(shadow: LioSamShadowGraph, count: int, step: float = 1.0, yaw: float = 0.0) -> None:
    q = np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])
    heading = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    start = len(shadow.keyframes)
    for k in range(start, start + count):
        shadow.add_keyframe(float(k), pose3(heading * step * k + [1.0, 1.0, 0.0], q))


def test_shadow_graph_gauge_and_first_gps_factor() -> None:
    """§1/§2.4: ~1e8 m² before any GPS factor, ~1 m² at the keyframe that gets one."""
    shadow = LioSamShadowGraph()
    _drive(shadow, 7)
    assert min(shadow.pose_variance_xy) > 1e7
    shadow.push_gps(sample(7.0, 8.0, 1.0, var=0.3))
    _drive(shadow, 1)
    assert len(shadow.gps_factors) == 1
    assert shadow.pose_variance_xy == pytest.approx((1.0, 1.0), rel=1e-3)
    _drive(shadow, 1)  # yaw still unobserved: lateral variance grows, along-track does not
    var_x, var_y = shadow.pose_variance_xy
    assert var_y > 2.0 and var_x < 1.1


def test_world_covariance_rotates_body_tangent() -> None:
    shadow = LioSamShadowGraph()
    _drive(shadow, 7, yaw=math.pi / 2)  # heading north: body x = world y
    shadow.push_gps(sample(7.0, 1.0, 8.0, var=0.3))
    _drive(shadow, 2, yaw=math.pi / 2)
    var_x, var_y = shadow.pose_variance_xy  # tangent: x along track, y lateral
    world = shadow.world_position_covariance([8])
    np.testing.assert_allclose(np.diag(world), [var_y, var_x], rtol=1e-6)
    joint = shadow.world_position_covariance([7, 8])
    assert joint.shape == (4, 4) and np.linalg.eigvalsh(joint).min() > 0
